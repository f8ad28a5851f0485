from laiflow.cli import main

raise SystemExit(main())
