"""Robot-style deployment of a trained visuomotor policy (issue 11)."""
