from etswarm.plant.role import main

raise SystemExit(main())
