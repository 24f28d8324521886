"""."""

__all__: list[str] = []  # the stage's modules are imported by name
