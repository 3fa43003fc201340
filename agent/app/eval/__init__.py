"""The evaluation harness: the viewpoint benchmark and its report, the perception and geometry evaluations, and
the measurement scripts the README's figures come from (`python -m agent.app.eval.<script> --help`)."""
