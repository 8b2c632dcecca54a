"""Evaluation harness: the paper's metrics (SR, OR, AELD), randomised-race evaluation
(nnod-eval), the endurance lap (nnod-endurance) and the indecision study."""
