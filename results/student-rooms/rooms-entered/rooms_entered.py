"""How many other rooms a checkpoint's policy enters in held-out episodes (a diagnostic added after
the data, not in student-rooms.toml's plan): for each run folder given, its final checkpoint on the
200 held-out episodes of its subtask, sampled policy, the same seeds as the evaluator's.

Prints per run: the mean of other rooms entered an episode, the share of episodes that enter none,
where the target starts in another room the share that enter the target's room and the success of
those that do; the share of steps facing a door and of each action over all steps.

    python results/student-rooms/rooms-entered/rooms_entered.py RUN_DIR... > rooms-entered.txt
"""
import json
import sys
from pathlib import Path

import numpy as np

from common.env.bonus import room_of
from common.env.factory import EnvConfig
from common.rl.evaluation import evaluate
from common.runtime.config import build
from common.rl.model import ModelConfig
from lab.checkpoint.evaluate import load, policy_of


def main(run_dir: Path) -> None:
    cfg = json.loads((run_dir / "config.json").read_text())
    worker = cfg["worker"]
    env_cfg = build(EnvConfig, worker["env"], "env")
    model_cfg = build(ModelConfig, worker["model"], "model")
    subtask = cfg["up"]["subtask"]
    model, version, frames = load(run_dir / "checkpoint.pt", model_cfg, env_cfg, (subtask,))
    per = {}  # episode -> dict
    actions = np.zeros(model_cfg.n_actions, int)
    facing = [0]

    def watch(episode, env, action, info, end):
        u = env.unwrapped
        where = room_of(u)
        here = where(*map(int, u.agent_pos))
        if action is None:
            target = tuple(info["target"]["pos"]) if isinstance(info.get("target"), dict) and "pos" in info["target"] else None
            per[episode] = {"start": here, "seen": {here}, "target_room": where(*target) if target else None,
                            "doors": {tuple(d["pos"]) for d in info["doors"]}}
            return
        actions[action] += 1
        facing[0] += tuple(map(int, u.front_pos)) in per[episode]["doors"]  # the cell in front, after the step
        if here is not None:
            per[episode]["seen"].add(here)
        if end is not None:
            per[episode]["success"] = end.outcome == "success"

    evaluate(policy_of(model, "sampled", "cpu"), subtask, 200, env=env_cfg, watch=watch)
    others = [len(e["seen"]) - 1 for e in per.values()]
    away = [e for e in per.values() if e["target_room"] is not None and e["target_room"] != e["start"]]
    reached = [e for e in away if e["target_room"] in e["seen"]]
    print(f"{run_dir.name} at {frames:,} frames: other rooms entered {sum(others) / len(others):.2f} an episode, "
          f"none in {sum(o == 0 for o in others)} of {len(others)}; target in another room: {len(away)}, "
          f"its room entered in {len(reached)}, of which {sum(e['success'] for e in reached)} succeed; "
          f"facing a door in {100 * facing[0] / actions.sum():.1f}% of steps; actions (left, right, forward, "
          f"toggle, pickup): {', '.join(f'{100 * a / actions.sum():.0f}%' for a in actions)}")


if __name__ == "__main__":
    for d in sys.argv[1:]:
        main(Path(d))
