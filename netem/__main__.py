from netem.process import main

raise SystemExit(main())
