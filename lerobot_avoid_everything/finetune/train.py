"""Fine-tuning with ROPE and DAgger on LeRobot's training pieces: `python -m lerobot_avoid_everything.finetune`.

The config extends LeRobot's `TrainPipelineConfig` (all of `lerobot-train`'s flags work: `--policy.path`,
`--dataset.*`, `--steps`, `--batch_size`, `--save_freq`, `--output_dir`, `--resume`), adding `--method`
(`rope`, `dagger`, or `dagger_rope`: conservative DAgger then ROPE, the paper's best recipe), `--rope.*`,
`--dagger.*` and the termination rules. The loop is built from LeRobot's `make_dataset`, `make_policy`,
`make_pre_post_processors`, `make_optimizer_and_scheduler`, `update_policy`, `save_checkpoint` and
`load_training_state`, so checkpoints load with `--policy.path` in `lerobot-eval` and `lerobot-train`, and a
killed run resumes with `--config_path=<checkpoint>/pretrained_model/train_config.json --resume=true`
(finished DAgger rounds are kept on disk and not redone).

Under several processes (`torchrun --nproc_per_node=N -m lerobot_avoid_everything.finetune ...`) the policy,
optimizer and scheduler are prepared by accelerate (DDP) and:
- ROPE: every process rolls out its own starts into its own buffers; they update together, once every process
  has a full batch (so the gradient all-reduces pair up);
- DAgger: the main process rolls out, queries the expert and writes each round's dataset once; every process
  then trains on the same rounds (the log records how many each one read);
- budgets and validation are decided once, on the main process, for all;
- only the main process writes checkpoints, the log and the state (which records `num_processes`).
"""

# No `from __future__ import annotations`: LeRobot's parser reads the config class from `parse`'s annotation.

import json
import logging
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import torch
from lerobot.configs import parser
from lerobot.configs.train import TrainPipelineConfig

from lerobot_avoid_everything.finetune.dagger import DaggerConfig, relabel_jobs, run_expert, states_of, write_relabelled
from lerobot_avoid_everything.finetune.rope import RopeBuffers, RopeConfig, episode_goals, rollout, sample_keys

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
        from lerobot_avoid_everything._resources import check_device, check_hub_reachable, check_repo_id

        check_device(self.policy.device or "cpu", "policy.device")
        if self.policy.push_to_hub:  # the push comes after the whole run: its Hub is checked first
            check_repo_id(self.policy.repo_id or "", "policy.repo_id")
            check_hub_reachable(self.policy.repo_id, "policy.push_to_hub")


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
        self.main = self.accelerator.is_main_process
        self.rank, self.world = self.accelerator.process_index, self.accelerator.num_processes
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
        # `model`: the policy itself, for rollouts and saving; `policy`: what the updates train (DDP under several
        # processes, which then start from the main process's weights).
        self.model = self.policy
        if self.world > 1:
            self.policy, self.optimizer, self.scheduler = self.accelerator.prepare(
                self.policy, self.optimizer, self.scheduler
            )
            torch.manual_seed(cfg.seed + 1000 * self.rank)  # each process its own shuffles, starts and noise
        self.state["num_processes"] = self.world
        self.t0 = time.perf_counter()
        self.log: list[dict] = []
        self.saved_step: int | None = None
        if cfg.resume and (self.out / LOG_FILE).exists():
            # The log goes on from the checkpoint: entries after it are redone by this run.
            self.log = [e for e in json.loads((self.out / LOG_FILE).read_text()) if e["step"] <= self.step]

    def check_data(self) -> None:
        """Settings that only the loaded dataset can refute, checked before any rollout or update: ValueError."""
        families = self.cfg.rope.rollout_families
        if families is not None and self.cfg.method in ("rope", "dagger_rope"):
            held = {t.split("/")[0] for t in self.dataset.meta.tasks.index}
            if not held & set(families.split(",")):
                raise ValueError(
                    f"`rope.rollout_families` {families!r}: the dataset holds none of them (it holds"
                    f" {sorted(held)}), so no rollout would ever be corrected"
                )

    # -- shared pieces -----------------------------------------------------------------------------------
    def loader(self, datasets: list, batch_size: int, workers: int | None = None):
        """Shuffled batches for ever; `workers=0` for one batch (worker processes would outlive it)."""
        data = datasets[0] if len(datasets) == 1 else torch.utils.data.ConcatDataset(datasets)
        workers = self.cfg.num_workers if workers is None else workers
        return _infinite(
            torch.utils.data.DataLoader(data, batch_size=batch_size, shuffle=True, drop_last=True, num_workers=workers)
        )

    def one_batch(self, size: int) -> dict:
        return next(self.loader([self.dataset], min(size, len(self.dataset)), workers=0))

    def everyone(self, flag: bool) -> bool:
        """`flag` on every process (a collective: each process calls it at the same point)."""
        if self.world == 1:
            return flag
        import torch.distributed as dist

        t = torch.tensor([int(flag)], device=self.device)
        dist.all_reduce(t, op=dist.ReduceOp.MIN)
        return bool(t.item())

    def from_main(self, obj):
        """The main process's `obj` on every process (a collective)."""
        if self.world == 1:
            return obj
        from accelerate.utils import broadcast_object_list

        return broadcast_object_list([obj], from_process=0)[0]

    def gathered(self, obj) -> list:
        if self.world == 1:
            return [obj]
        from accelerate.utils import gather_object

        return gather_object([obj])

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
        self.accelerator.wait_for_everyone()
        if self.main:
            save_checkpoint(ckpt, self.step, self.cfg, self.model, self.optimizer, self.scheduler, self.pre, self.post)
            update_last_checkpoint(ckpt)
            (self.out / STATE_FILE).write_text(json.dumps(self.state, indent=2))
            self.write_log()
        self.saved_step = self.step
        self.accelerator.wait_for_everyone()
        return ckpt

    def write_log(self) -> None:
        (self.out / LOG_FILE).write_text(json.dumps(self.log, indent=2))

    def out_of_budget(self) -> bool:
        """The step budget, or the main process's clock (a collective under several processes)."""
        over_time = self.cfg.time_budget_s is not None and time.perf_counter() - self.t0 >= self.cfg.time_budget_s
        return self.step >= self.cfg.steps or self.from_main(over_time)

    def validate_rollouts(self) -> dict:
        """Collision and reaching rates (%) of policy rollouts from dataset states (sphere model), on the main
        process, handed to all."""
        result = None
        if self.main:
            batch = self.one_batch(self.cfg.validation_rollouts)
            out = rollout(self.model, self.to_device(states_of(batch)), self.cfg.rope.horizon)
            result = {
                "collision_pct": 100.0 * out["collided"].float().mean().item(),
                "reached_pct": 100.0 * out["reached"].float().mean().item(),
            }
        return self.from_main(result)

    def record(self, entry: dict) -> None:
        if not self.main:
            return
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
            if self.main:  # one relabelling and one dataset per round, whatever the number of processes
                self.relabel_round(r, family)
            self.state = self.from_main(self.state)
            extra = [LeRobotDataset(rid, root=rt) for rt, rid in self.state["dagger_datasets"]]
            data = self.loader([self.dataset, *extra], self.cfg.batch_size)
            info = {"loss": float("nan")}
            for _ in range(d.steps_per_round):
                if self.out_of_budget():
                    break
                info = self.update(next(data))
            rounds_read = self.gathered(len(extra))
            self.record({"phase": "dagger_train", "round": r, "loss": info["loss"], "rounds_read": rounds_read})
            self.save()

    def relabel_round(self, r: int, family: str) -> None:
        d = self.cfg.dagger
        t0 = time.perf_counter()
        batch = self.one_batch(d.rollouts_per_round)
        jobs, stats = relabel_jobs(self.model, self.to_device(states_of(batch)), d, self.cfg.seed + 1000 * r)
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

    # -- ROPE --------------------------------------------------------------------------------------------
    def rope(self) -> None:
        rc = self.cfg.rope
        buffers = RopeBuffers(rc, sample_keys(self.dataset.meta.features))
        starts = self.loader([self.dataset], min(rc.rollout_batch_size, len(self.dataset)))
        goals = None
        if rc.rollout_goal_rule is not None:
            goals = episode_goals(self.dataset.root, rc.rollout_goal_rule).to(self.device)
        idle = 0
        while not self.out_of_budget():
            batch = self.to_device(next(starts))
            goal = None if goals is None else goals[batch["episode_index"].long()]
            buffers.collect(self.model, batch, goal, rc.rolled_out(batch["task"]))
            ready = self.everyone(buffers.ready(self.cfg.batch_size))  # an update only when every process has a batch
            idle = 0 if ready else idle + 1
            if idle >= rc.max_idle_rounds:  # e.g. a policy that no longer collides cannot fill r · b corrections
                self.record({"phase": "rope", "stopped": f"no full batch after {idle} rollout rounds", **buffers.stats})
                return
            while ready and not self.out_of_budget():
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
                ready = self.everyone(buffers.ready(self.cfg.batch_size))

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
        if self.cfg.policy.push_to_hub and self.main:  # as lerobot-train does; the card records the settings
            self.model.push_model_to_hub(self.cfg, dataset_meta=self.dataset.meta)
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
    finetuner = Finetuner(cfg)
    try:
        finetuner.check_data()
    except ValueError as exc:
        fail(PROG, flag_names(error_text(exc)))
    finetuner.run()


if __name__ == "__main__":
    main()
