"""Evaluation of policies and classical baselines on the simulated reaching task (metrics, runner, report).

`python -m lerobot_avoid_everything.evaluation --help` runs it; `metrics.judge_trajectory` is the one judge.
"""
