"""The ``redsim`` console script (filled in below)."""


def main(argv: list[str] | None = None) -> int:
    return 0
