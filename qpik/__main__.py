from qpik.cli import main

raise SystemExit(main())
