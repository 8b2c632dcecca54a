"""Evaluation harness: the paper's metrics (SR, OR, AELD), randomised-race evaluation
(nnod-eval: `eval`, its methods `methods`, batched trials `trials`, `--ros` trials
`ros_trials`), the endurance lap (nnod-endurance), the lap (nnod-lap) and the indecision study."""
