"""Learning pipeline: the expert (`expert`), the dataset and nnod-collect (`data`), networks
(`networks`), the differentiable inverse game and losses (`inverse_game`), training (`train`,
its sharded step `steps`, DAgger `dagger`, closed-loop selection `select`), checkpoints
(`checkpoint`) and the trained models' policies (`learned_policy`). See docs/LEARNING.md."""
