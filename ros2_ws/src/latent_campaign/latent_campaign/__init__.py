"""The scripted study of Section 6 of the paper: campaign orchestrator, bag replay and
report."""
