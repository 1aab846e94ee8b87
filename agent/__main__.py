from etswarm.agent.host import main

raise SystemExit(main())
