from corerl.cli import main

raise SystemExit(main())
