"""Linearization, gains, the design, the controller registry and laws, certificates, the python-control bridge."""

__all__: list[str] = []  # import the submodules
