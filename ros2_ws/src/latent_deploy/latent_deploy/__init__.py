"""Robot-style deployment of a trained visuomotor policy."""
