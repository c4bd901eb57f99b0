"""Bench2Drive closed-loop results: loading leaderboard checkpoints and computing the paper's metrics."""
