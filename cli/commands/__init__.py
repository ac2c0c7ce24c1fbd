"""One module per command; each exposes ``main`` with Typer-annotated parameters."""
