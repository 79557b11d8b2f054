from lgdkit.cli import main

raise SystemExit(main())
