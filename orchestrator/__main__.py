"""``python -m orchestrator`` = ``boomsim``."""
from .cli import main

raise SystemExit(main())
