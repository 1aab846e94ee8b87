"""Runs over many machines: the per-machine daemon (`daemon`) and the site router it starts per run
(`site_router`), the orchestrator's client of the daemons (`client`), the lab's shared secret and the
signed requests built on it (`secret`), and every process's credentials and key permissions (`auth`)."""
