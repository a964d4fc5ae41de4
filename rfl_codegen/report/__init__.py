"""Text, tables, figures and the paper reproduction report."""

__all__: list[str] = []  # import the submodules
