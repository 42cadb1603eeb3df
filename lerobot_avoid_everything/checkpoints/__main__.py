"""`python -m lerobot_avoid_everything.checkpoints`: print the shipped CPU checkpoint's path."""

from lerobot_avoid_everything._cli import ArgumentParser
from lerobot_avoid_everything.checkpoints import cpu_checkpoint

if __name__ == "__main__":
    ArgumentParser(
        prog="python -m lerobot_avoid_everything.checkpoints",
        description="Print the path of the CPU checkpoint shipped in the package (for --policy.path).",
    ).parse_args()
    print(cpu_checkpoint())
