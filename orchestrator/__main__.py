"""``python -m orchestrator`` = ``boomsim``."""
from .cli import entry

entry()
