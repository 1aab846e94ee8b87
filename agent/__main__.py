from etswarm.runtime.parent import die_with_parent

die_with_parent()

from etswarm.agent.host import main  # noqa: E402

raise SystemExit(main())
