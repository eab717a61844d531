from gemlab.cli import main

raise SystemExit(main())
