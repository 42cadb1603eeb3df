"""ROPE and DAgger fine-tuning of the Mπformer on LeRobot's training loop (`python -m lerobot_avoid_everything.finetune`)."""
