"""References, sensors and the closed-loop simulator."""

__all__: list[str] = []  # import the submodules
