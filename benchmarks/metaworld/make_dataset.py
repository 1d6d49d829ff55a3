"""Expert demonstrations from a simulator phasebench does not own, written by LeRobot's own
writer: Meta-World's scripted policies (metaworld on PyPI, over MuJoCo) on MT1 tasks (each
reset draws one of the task's 50 object and goal placements), three cameras rendered with
MuJoCo's renderer, saved with `LeRobotDataset.create(..., use_videos=True)` as LeRobot records
by default (AV1 video).

An episode runs until the policy succeeds and `--after` more steps (a short hold at the goal),
or `--max-steps`; every step is a frame. Episodes are kept whether they succeed or not, and
each episode's success is written to `meta/metaworld.json` beside LeRobot's files.

Usage: python make_dataset.py --tasks drawer-open-v3[,door-open-v3...] --episodes N --out DIR
       [--seed S] [--size 96] [--cameras corner,corner2,corner3]
Needs MUJOCO_GL=egl (or osmesa) on a machine without a display.
"""
import argparse
import json
import os
import shutil
import time

import gymnasium as gym
import metaworld  # noqa: F401  (registers the Meta-World environments)
import mujoco
import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from metaworld.policies import ENV_POLICY_MAP

# What a person would ask the robot to do, per task.
INSTRUCTIONS = {
    "drawer-open-v3": "open the drawer",
    "door-open-v3": "open the door",
    "window-open-v3": "slide the window open",
    "button-press-topdown-v3": "press the button from the top",
    "drawer-close-v3": "close the drawer",
}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--tasks", required=True)
    ap.add_argument("--episodes", type=int, required=True, help="per task")
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--size", type=int, default=96)
    ap.add_argument("--cameras", default="corner,corner2,corner3")
    ap.add_argument("--max-steps", type=int, default=200)
    ap.add_argument("--after", type=int, default=10)
    ap.add_argument("--fps", type=int, default=30)
    a = ap.parse_args()
    tasks = a.tasks.split(",")
    cameras = a.cameras.split(",")
    envs = {}
    for i, t in enumerate(tasks):
        env = gym.make("Meta-World/MT1", env_name=t, seed=a.seed + 1000 * i)
        model = env.unwrapped.model
        # No multisampling and no shadows: a software renderer (Mesa's llvmpipe) draws a
        # frame 9x faster without them (13 ms instead of 118 at 96 px), the scene otherwise
        # the same.
        model.vis.quality.offsamples = 0
        model.light_castshadow[:] = 0
        envs[t] = (env, ENV_POLICY_MAP[t](), mujoco.Renderer(model, a.size, a.size))
    first = envs[tasks[0]][0]
    features = {
        f"observation.images.{c}": {
            "dtype": "video",
            "shape": (a.size, a.size, 3),
            "names": ["height", "width", "channels"],
        }
        for c in cameras
    }
    features["observation.state"] = {
        "dtype": "float32",
        "shape": first.observation_space.shape,
        "names": None,
    }
    features["action"] = {"dtype": "float32", "shape": first.action_space.shape, "names": None}
    # Written under OUT.partial and renamed when complete: a half-written dataset never
    # looks like one.
    partial = a.out.rstrip("/") + ".partial"
    if os.path.exists(a.out):
        raise SystemExit(f"{a.out}: already exists")
    if os.path.exists(partial):
        shutil.rmtree(partial)
    ds = LeRobotDataset.create(
        "phasebench/metaworld", fps=a.fps, features=features, root=partial, use_videos=True
    )
    started = time.time()
    episodes = []
    # Tasks interleaved, episode by episode, so that any split holds every task.
    for k in range(a.episodes):
        for t in tasks:
            env, policy, renderer = envs[t]
            obs, _ = env.reset(seed=a.seed + 100_003 * len(episodes) + 7)
            success_at, steps = None, 0
            for step in range(a.max_steps):
                action = np.clip(policy.get_action(obs), -1.0, 1.0).astype(np.float32)
                frame = {"task": INSTRUCTIONS.get(t, t), "action": action,
                         "observation.state": obs.astype(np.float32)}
                for c in cameras:
                    renderer.update_scene(env.unwrapped.data, camera=c)
                    # MuJoCo renders Meta-World's cameras upside down.
                    frame[f"observation.images.{c}"] = np.ascontiguousarray(renderer.render()[::-1])
                ds.add_frame(frame)
                steps += 1
                obs, _, _, _, info = env.step(action)
                if info["success"] and success_at is None:
                    success_at = step
                if success_at is not None and step >= success_at + a.after:
                    break
            ds.save_episode()
            episodes.append({"episode_index": len(episodes), "task": t, "frames": steps,
                             "success": success_at is not None, "success_at": success_at})
            print(f"episode {len(episodes) - 1} {t}: {steps} frames, "
                  f"success {'at ' + str(success_at) if success_at is not None else 'no'}",
                  flush=True)
    ds.finalize()
    with open(os.path.join(partial, "meta", "metaworld.json"), "w") as f:
        json.dump({"tasks": tasks, "cameras": cameras, "seed": a.seed, "size": a.size,
                   "episodes": episodes}, f, indent=1)
    os.rename(partial, a.out)
    ok = sum(e["success"] for e in episodes)
    print(f"wrote {a.out}: {len(episodes)} episodes ({ok} successful), "
          f"{sum(e['frames'] for e in episodes)} frames, {time.time() - started:.0f} s")
    os._exit(0)  # MuJoCo's EGL contexts fail to free at interpreter exit


if __name__ == "__main__":
    main()
