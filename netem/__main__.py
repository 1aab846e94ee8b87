from etswarm.netem.role import main

raise SystemExit(main())
