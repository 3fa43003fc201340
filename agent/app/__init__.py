"""The application: the `gope` command and what it wires together (config to drivers, dry-run, real run, `hw`).

The top layer: it may import the brain, the drivers and the mocks; nothing below imports it. The evaluation harness
(benchmark, reports, measurement scripts) is `agent.app.eval`.
"""
