"""`python -m gem` is the `gemlab` command."""
from gemlab.cli import main

raise SystemExit(main())
