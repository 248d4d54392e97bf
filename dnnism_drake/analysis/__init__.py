"""Analysis of runs: figures of merit as pure functions of logs (metrics), plots, replays."""
