from sim.report.cli import main

raise SystemExit(main())
