"""The engines: how a run's roles are started and driven, and what they send back.

In-process (`inprocess`: every role on the in-process bus) or distributed (`launcher`: one OS process
per role, `processes`, `ports`, `remote` for processes that join from elsewhere, `supervisor` watching
them), both given their roles' configuration by `role_configs` and gathered by one `collector`;
`execute` is the one entry that `etswarm run` and every study call; `run_options` what it is asked.
"""
