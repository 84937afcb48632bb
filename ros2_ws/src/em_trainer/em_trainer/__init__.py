"""EM policy training (TRPO-style E-step, supervised M-step) with an image-input policy over
latent actions; the em_trainer node."""
