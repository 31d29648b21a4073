"""``python -m orchestration.paper``."""

from .cli import main

raise SystemExit(main())
