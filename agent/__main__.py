from agent.host import main

raise SystemExit(main())
