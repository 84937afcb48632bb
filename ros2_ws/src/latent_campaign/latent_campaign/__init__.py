"""The scripted study of Section 6 of the paper: campaign orchestrator, bag recorder node,
bag replay and report."""
