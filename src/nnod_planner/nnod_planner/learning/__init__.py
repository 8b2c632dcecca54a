"""Learning pipeline: data collection (`data`), networks (`networks`), the differentiable
inverse game and losses (`inverse_game`), training and checkpoints (`train`), and a training
step benchmark (`bench`). See docs/LEARNING.md."""
