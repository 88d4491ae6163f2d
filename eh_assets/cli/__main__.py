"""``python -m eh_assets.cli`` = ``eh``."""

from eh_assets.cli import app

app(prog_name="eh")
