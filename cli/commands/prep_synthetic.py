"""`egoflow prep synthetic`."""

from cli.common import not_available


def main() -> None:
    """Not available yet."""
    not_available("prep synthetic")
