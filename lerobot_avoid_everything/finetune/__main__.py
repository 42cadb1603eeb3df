from lerobot_avoid_everything.finetune.train import main

main()
