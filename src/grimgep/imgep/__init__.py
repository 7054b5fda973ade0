"""The underlying goal explorer (RIG / Skew-Fit style IMGEP): reward VAE, goal-conditioned SAC,
HER buffer and the goal samplers. Sees pixels only; imports nothing above it."""
