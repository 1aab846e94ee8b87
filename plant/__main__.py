from plant.process import main

raise SystemExit(main())
