from etswarm.plant.process import main

raise SystemExit(main())
