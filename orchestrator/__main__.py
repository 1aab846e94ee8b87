from etswarm.orchestrator.cli import main

raise SystemExit(main())
