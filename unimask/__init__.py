"""UNIMASK-M: one masked autoencoder for forecasting, inbetweening, completion and occlusion repair of human motion."""

__version__ = "0.1.0"
