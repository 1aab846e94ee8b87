from etswarm.netem.process import main

raise SystemExit(main())
