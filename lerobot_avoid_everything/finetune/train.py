"""Fine-tuning with ROPE and DAgger on LeRobot's training pieces: `python -m lerobot_avoid_everything.finetune`.

The config extends LeRobot's `TrainPipelineConfig` (all of `lerobot-train`'s flags work: `--policy.path`,
`--dataset.*`, `--steps`, `--batch_size`, `--save_freq`, `--output_dir`, `--resume`), adding `--method`
(`rope`, `dagger`, or `dagger_rope`: conservative DAgger then ROPE, the paper's best recipe), `--rope.*`,
`--dagger.*` and the termination rules. The loop is built from LeRobot's `make_dataset`, `make_policy`,
`make_pre_post_processors`, `make_optimizer_and_scheduler`, `update_policy`, `save_checkpoint` and
`load_training_state`, so checkpoints load with `--policy.path` in `lerobot-eval` and `lerobot-train`, and a
killed run resumes with `--config_path=<checkpoint>/pretrained_model/train_config.json --resume=true`
(finished DAgger rounds are kept on disk and not redone).
"""

# No `from __future__ import annotations`: LeRobot's parser reads the config class from `finetune`'s annotation.

import json
import logging
import os
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import torch
from lerobot.configs import parser
from lerobot.configs.train import TrainPipelineConfig

from lerobot_avoid_everything.finetune.dagger import DaggerConfig, relabel_jobs, run_expert, states_of, write_relabelled
from lerobot_avoid_everything.finetune.rope import RopeBuffers, RopeConfig, rollout, sample_keys

METHODS = ("rope", "dagger", "dagger_rope")
STATE_FILE = "finetune_state.json"
LOG_FILE = "finetune_log.json"  # one entry per update, DAgger round and validation, written with each checkpoint


@dataclass
class FinetuneConfig(TrainPipelineConfig):
    method: str = "rope"
    rope: RopeConfig = field(default_factory=RopeConfig)
    dagger: DaggerConfig = field(default_factory=DaggerConfig)
    # Termination: the step budget (`--steps`), a wall-clock budget, or a validation collision rate.
    time_budget_s: float | None = None
    validate_every: int = 0  # policy updates between validations (0: at the end only)
    validation_rollouts: int = 32
    target_collision_pct: float | None = None  # stop once validation rollouts collide this rarely

    def validate(self) -> None:
        # Every setting checked before LeRobot loads anything: a run that trains and then fails (no validation
        # rollout to end on, a negative budget) loses its work, and a missing checkpoint would otherwise surface
        # as LeRobot's Hub-id error.
        from lerobot_avoid_everything._cli import check_at_least, check_positive_finite
        from lerobot_avoid_everything.policy.loading import resolve_checkpoint

        if int(os.environ.get("WORLD_SIZE", "1")) > 1:
            raise ValueError(
                "fine-tuning runs on one process (its rollouts and expert queries are not split across processes);"
                " run it without torchrun / accelerate launch"
            )
        check_at_least({"steps": self.steps, "batch_size": self.batch_size}, 1)
        check_at_least({"validation_rollouts": self.validation_rollouts}, 1)
        check_at_least({"validate_every": self.validate_every, "num_workers": self.num_workers}, 0)
        if self.time_budget_s is not None:
            check_positive_finite({"time_budget_s": self.time_budget_s})
        pct = self.target_collision_pct
        if pct is not None and not (isinstance(pct, int | float) and 0 <= pct <= 100):
            raise ValueError(f"`target_collision_pct` must be in [0, 100], got {pct!r}")
        if self.method not in METHODS:
            raise ValueError(f"`method` must be one of {METHODS}, got {self.method!r}")
        policy_path = parser.get_path_arg("policy")
        if policy_path and not self.resume:
            resolve_checkpoint(policy_path, "policy.path")
        elif self.policy is None and not self.resume:
            raise ValueError("fine-tuning starts from a checkpoint: pass `--policy.path=<.../pretrained_model>`")
        super().validate()
        if self.policy is None or (self.policy.pretrained_path is None and not self.resume):
            raise ValueError("fine-tuning starts from a checkpoint: pass `--policy.path=<.../pretrained_model>`")
        if self.policy.type != "avoid_everything":
            raise ValueError(f"ROPE/DAgger fine-tune the avoid_everything policy, got `{self.policy.type}`")


def _infinite(loader):
    while True:
        yield from loader


class Finetuner:
    """The state of one fine-tuning run and its two phases."""

    def __init__(self, cfg: FinetuneConfig):
        from accelerate import Accelerator
        from lerobot.datasets.factory import make_dataset
        from lerobot.optim.factory import make_optimizer_and_scheduler
        from lerobot.policies import make_policy, make_pre_post_processors
        from lerobot.utils.random_utils import set_seed

        self.cfg = cfg
        set_seed(cfg.seed)
        self.accelerator = Accelerator(step_scheduler_with_optimizer=False, cpu=cfg.policy.device == "cpu")
        self.device = self.accelerator.device
        self.dataset = make_dataset(cfg)
        self.policy = make_policy(cfg=cfg.policy, ds_meta=self.dataset.meta)
        self.pre, self.post = make_pre_post_processors(
            cfg.policy,
            pretrained_path=cfg.policy.pretrained_path,
            preprocessor_overrides={"device_processor": {"device": self.device.type}},
        )
        self.optimizer, self.scheduler = make_optimizer_and_scheduler(cfg, self.policy)
        self.step = 0
        self.out = Path(cfg.output_dir)
        # expert_wall_s: wall time of the expert's queries (its workers run in parallel); run_wall_s: of the run.
        self.state = {"dagger_rounds_done": 0, "dagger_datasets": [], "expert_wall_s": 0.0, "run_wall_s": 0.0}
        if cfg.resume:
            from lerobot.common.train_utils import load_training_state

            self.step, self.optimizer, self.scheduler = load_training_state(
                Path(cfg.checkpoint_path), self.optimizer, self.scheduler
            )
            if (self.out / STATE_FILE).exists():
                self.state = json.loads((self.out / STATE_FILE).read_text())
        self.t0 = time.perf_counter()
        self.log: list[dict] = []
        self.saved_step: int | None = None
        if cfg.resume and (self.out / LOG_FILE).exists():
            # The log goes on from the checkpoint: entries after it are redone by this run.
            self.log = [e for e in json.loads((self.out / LOG_FILE).read_text()) if e["step"] <= self.step]

    # -- shared pieces -----------------------------------------------------------------------------------
    def loader(self, datasets: list, batch_size: int):
        data = datasets[0] if len(datasets) == 1 else torch.utils.data.ConcatDataset(datasets)
        return _infinite(
            torch.utils.data.DataLoader(
                data, batch_size=batch_size, shuffle=True, drop_last=True, num_workers=self.cfg.num_workers
            )
        )

    def to_device(self, batch: dict) -> dict:
        return {k: v.to(self.device) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}

    def update(self, batch: dict) -> dict:
        from lerobot.scripts.lerobot_train import update_policy
        from lerobot.utils.logging_utils import AverageMeter, MetricsTracker

        meters = {
            "loss": AverageMeter("loss", ":.3f"),
            "grad_norm": AverageMeter("grdn", ":.3f"),
            "lr": AverageMeter("lr", ":0.1e"),
            "update_s": AverageMeter("updt_s", ":.3f"),
        }
        tracker = MetricsTracker(self.cfg.batch_size, len(self.dataset), self.dataset.num_episodes, meters)
        _, info = update_policy(
            tracker,
            self.policy,
            self.pre(batch),
            self.optimizer,
            self.cfg.optimizer.grad_clip_norm,
            self.accelerator,
            self.scheduler,
        )
        self.step += 1
        if self.cfg.save_freq and self.step % self.cfg.save_freq == 0:
            self.save()
        return {"loss": tracker.loss.val, **(info or {})}

    def save(self) -> Path:
        from lerobot.common.train_utils import get_step_checkpoint_dir, save_checkpoint, update_last_checkpoint

        ckpt = get_step_checkpoint_dir(self.out, self.cfg.steps, self.step)
        save_checkpoint(ckpt, self.step, self.cfg, self.policy, self.optimizer, self.scheduler, self.pre, self.post)
        update_last_checkpoint(ckpt)
        (self.out / STATE_FILE).write_text(json.dumps(self.state, indent=2))
        self.saved_step = self.step
        self.write_log()
        return ckpt

    def write_log(self) -> None:
        (self.out / LOG_FILE).write_text(json.dumps(self.log, indent=2))

    def out_of_budget(self) -> bool:
        over_time = self.cfg.time_budget_s is not None and time.perf_counter() - self.t0 >= self.cfg.time_budget_s
        return self.step >= self.cfg.steps or over_time

    def validate_rollouts(self) -> dict:
        """Collision and reaching rates (%) of policy rollouts from dataset states (sphere model)."""
        batch = next(self.loader([self.dataset], min(self.cfg.validation_rollouts, len(self.dataset))))
        out = rollout(self.policy, self.to_device(states_of(batch)), self.cfg.rope.horizon)
        return {
            "collision_pct": 100.0 * out["collided"].float().mean().item(),
            "reached_pct": 100.0 * out["reached"].float().mean().item(),
        }

    def record(self, entry: dict) -> None:
        entry = {"step": self.step, "elapsed_s": time.perf_counter() - self.t0, **entry}
        self.log.append(entry)
        logging.info(json.dumps(entry))
        if self.saved_step == self.step:  # the update was checkpointed before its entry was recorded
            self.write_log()

    # -- DAgger ------------------------------------------------------------------------------------------
    def dagger(self) -> None:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        d = self.cfg.dagger
        family = self.dataset.meta.tasks.index[0].split("/")[0] if len(self.dataset.meta.tasks) else ""
        for r in range(self.state["dagger_rounds_done"], d.rounds):
            if self.out_of_budget():
                return
            t0 = time.perf_counter()
            batch = next(self.loader([self.dataset], min(d.rollouts_per_round, len(self.dataset))))
            jobs, stats = relabel_jobs(self.policy, self.to_device(states_of(batch)), d, self.cfg.seed + 1000 * r)
            t_expert = time.perf_counter()
            results, expert_s = run_expert(jobs, d.workers)
            expert_wall_s = time.perf_counter() - t_expert
            root = self.out / "dagger" / f"round_{r:03d}"
            repo_id = f"local/dagger_round_{r:03d}"
            n = write_relabelled(root, repo_id, jobs, results, family, int(self.dataset.meta.fps))
            if n:
                self.state["dagger_datasets"].append([str(root), repo_id])
            self.state["dagger_rounds_done"] = r + 1
            self.state["expert_wall_s"] += expert_wall_s
            reasons = Counter(res[1] for res in results)
            self.record(
                {
                    "phase": "dagger",
                    "round": r,
                    **stats,
                    "expert_queries": len(jobs),
                    "relabelled_episodes": n,
                    "expert_outcomes": dict(reasons),
                    # answered queries whose start lay inside the expert's margin (moved out of it first)
                    "answered_from_inside_margin": sum(1 for res in results if res[0] is not None and res[3]),
                    # answered queries whose every goal lay inside the margin (entered from outside it)
                    "answered_into_margin": sum(1 for res in results if res[0] is not None and res[4]),
                    "expert_s": expert_s,  # summed over the queries, as if one worker
                    "expert_wall_s": expert_wall_s,
                    "round_wall_s": time.perf_counter() - t0,
                }
            )
            extra = [LeRobotDataset(rid, root=rt) for rt, rid in self.state["dagger_datasets"]]
            data = self.loader([self.dataset, *extra], self.cfg.batch_size)
            info = {"loss": float("nan")}
            for _ in range(d.steps_per_round):
                if self.out_of_budget():
                    break
                info = self.update(next(data))
            self.record({"phase": "dagger_train", "round": r, "loss": info["loss"]})
            self.save()

    # -- ROPE --------------------------------------------------------------------------------------------
    def rope(self) -> None:
        rc = self.cfg.rope
        buffers = RopeBuffers(rc, sample_keys(self.dataset.meta.features))
        starts = self.loader([self.dataset], min(rc.rollout_batch_size, len(self.dataset)))
        idle = 0
        while not self.out_of_budget():
            buffers.collect(self.policy, self.to_device(next(starts)))
            idle = 0 if buffers.ready(self.cfg.batch_size) else idle + 1
            if idle >= rc.max_idle_rounds:  # e.g. a policy that no longer collides cannot fill r · b corrections
                self.record({"phase": "rope", "stopped": f"no full batch after {idle} rollout rounds", **buffers.stats})
                return
            while buffers.ready(self.cfg.batch_size) and not self.out_of_budget():
                batch = buffers.pop_batch(self.cfg.batch_size)
                info = self.update(batch)
                self.record(
                    {
                        "phase": "rope",
                        "loss": info["loss"],
                        "corrections_in_batch": int(batch["is_correction"].sum()),
                        "batch_size": len(batch["is_correction"]),
                        **buffers.stats,
                    }
                )
                if self.cfg.validate_every and self.step % self.cfg.validate_every == 0 and self.stop_on_validation():
                    return

    def stop_on_validation(self) -> bool:
        v = self.validate_rollouts()
        self.record({"phase": "validation", **v})
        return self.cfg.target_collision_pct is not None and v["collision_pct"] <= self.cfg.target_collision_pct

    def run(self) -> Path:
        if self.cfg.method in ("dagger", "dagger_rope"):
            self.dagger()
        if self.cfg.method in ("rope", "dagger_rope"):
            self.rope()
        elif not self.out_of_budget():  # plain DAgger: spend the rest of the budget on the mixed data
            from lerobot.datasets.lerobot_dataset import LeRobotDataset

            extra = [LeRobotDataset(rid, root=rt) for rt, rid in self.state["dagger_datasets"]]
            data = self.loader([self.dataset, *extra], self.cfg.batch_size)
            while not self.out_of_budget():
                self.update(next(data))
        self.stop_on_validation()
        self.state["run_wall_s"] += time.perf_counter() - self.t0
        if self.state["expert_wall_s"]:
            self.state["expert_time_share"] = self.state["expert_wall_s"] / self.state["run_wall_s"]
        ckpt = self.save()
        logging.info(f"checkpoint: {ckpt / 'pretrained_model'}")
        if self.cfg.policy.push_to_hub:  # as lerobot-train does; the card records the fine-tuning settings
            self.policy.push_model_to_hub(self.cfg, dataset_meta=self.dataset.meta)
            self.pre.push_to_hub(self.cfg.policy.repo_id)
            self.post.push_to_hub(self.cfg.policy.repo_id)
        return ckpt


PROG = "python -m lerobot_avoid_everything.finetune"


@parser.wrap()
def parse(cfg: FinetuneConfig) -> FinetuneConfig:
    """The command line through LeRobot's parser (its `.path` handling and plugins), validated: every setting
    checked, the checkpoint resolved, before any work."""
    import lerobot_avoid_everything.policy  # noqa: F401  (registers the policy type)

    cfg.validate()
    return cfg


def finetune(cfg: FinetuneConfig | None = None) -> Path:
    return Finetuner(cfg if cfg is not None else parse()).run()


def main() -> None:
    from draccus.utils import DraccusException
    from lerobot.utils.import_utils import register_third_party_plugins
    from lerobot.utils.utils import init_logging

    from lerobot_avoid_everything._cli import USER_ERRORS, config_error_message, error_text, fail, flag_names

    init_logging()
    register_third_party_plugins()
    try:
        cfg = parse()
    except DraccusException as exc:
        fail(PROG, config_error_message(exc))
    except USER_ERRORS as exc:
        fail(PROG, flag_names(error_text(exc)))
    except SystemExit as exc:  # LeRobot's parser prints its one-line decode error and exits 1
        if exc.code == 1:
            sys.exit(2)
        raise
    Finetuner(cfg).run()


if __name__ == "__main__":
    main()
