"""C generation: options, formatting, emission, build, cross-checks, firmware, op counts."""

__all__: list[str] = []  # import the submodules
