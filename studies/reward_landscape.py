"""What a PlaygroundRGB run's reward and critic say about reaching an Object-room goal.

    python studies/reward_landscape.py RUN_DIR [RUN_DIR ...] --out docs/probe/landscape
    python studies/reward_landscape.py --pixels grimgep/PlaygroundRGB-v1 grimgep/PlaygroundRGB-v2

A diagnostic of the learnability probe (``docs/probe``): a run that learns every Start-room
goal and no Object-room goal ends each Object-room episode in the Start room with the gripper
where the goal's gripper is. This measures, from the run's checkpoint alone, the three things
that could hold it there:

- **the reward**: ``r(s, g) = -||z(s) - z(g)||`` (the run's reward VAE, ``latent_reward``) along
  the straight walk from the Start-room centre east through the door to the Object-room centre,
  for each of the 25 Object-room test goals (gripper open, objects where reset puts them), and
  the best reward over a 17x17 grid of open-gripper positions in each of the two rooms;
- **the critic**: ``min_k Q_k(s, pi(s, g), g)`` along the same walk (``pi`` deterministic);
- **the policy**: the mean x-component of ``pi(s, g)`` at each point of the walk (positive: it
  heads east, towards the Object room);
- **the pixels**: the same walk and grids scored by ``-||x(s) - x(g)||_2 / 255`` on the raw images,
  which tells a property of the rendering apart from one of the VAE;
- **the test episodes**: the deterministic policy on the 25 Object-room test goals (the run's
  evaluation), scored finer than success: the share of episodes ending in the Object room, with
  an object moved off its reset place, and the share of objects within 0.2 of their goal place;
- **the data**: the share of the buffer's states in each room and the share of its episodes
  that ever enter the Object room (what HER and the reward VAE learn from).

``--pixels ENV_ID ...`` needs no run: the pixel rows alone, for each env version.

Writes ``landscape.png`` (one column per run) and ``landscape.json`` into ``--out``; prints a
Markdown table. Reads the run folder only (copy a live run first).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib

import numpy as np
import torch


def walk_states(step: float) -> tuple[list, np.ndarray, int]:
    """The Start-room centre east to the door, then the Object room's west edge to its centre,
    at ``step`` per point (the positions a gripper stepping east at full speed takes).

    Returns ``(states, x (P,), index of the first Object-room point)``; ``x`` is the gripper's
    position in the frame of the Start room (the Object room is 2 east)."""
    from grimgep.envs import playground as pg

    edge = pg.INNER - pg.GRIPPER_HALF * 0.5  # the gripper's reach inside a room (0.795)
    start_x = np.arange(0.0, edge + 1e-9, step)
    object_x = np.append(np.arange(-edge, -1e-9, step), 0.0)  # the env's steps, then the centre itself
    states = [pg.PlaygroundState(room=pg.START, gripper=np.array([x, 0.0])) for x in start_x]
    states += [pg.PlaygroundState(room=pg.OBJECT, gripper=np.array([x, 0.0])) for x in object_x]
    x = np.concatenate([start_x, object_x + 2 * pg.INNER])
    return states, x, len(start_x)


def grid_states(room: int, n: int = 17) -> list:
    from grimgep.envs import playground as pg

    edge = pg.INNER - pg.GRIPPER_HALF * 0.5
    g = np.linspace(-edge, edge, n)
    return [pg.PlaygroundState(room=room, gripper=np.array([x, y])) for y in g for x in g]


def pixel_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a (N, H, W, 3), b (G, H, W, 3)`` uint8 -> ``||a_i - b_j||_2 / 255`` as ``(N, G)``."""
    fa = a.reshape(len(a), -1).astype(np.float64) / 255
    fb = b.reshape(len(b), -1).astype(np.float64) / 255
    sq = (fa**2).sum(1)[:, None] + (fb**2).sum(1)[None] - 2 * fa @ fb.T  # (N, G)
    return np.sqrt(np.maximum(sq, 0.0))


def pixel_landscape(env_id: str, step: float = 0.15) -> dict:
    """The pixel rows of :func:`measure` for an env version alone (no run needed)."""
    import gymnasium as gym

    from grimgep.envs import playground as pg

    env = gym.make(env_id).unwrapped
    render = lambda states: np.stack([env.render_state(s) for s in states])  # noqa: E731
    x_goal = render(env.test_states("object"))  # (G, H, W, 3)
    walk, x, first_object = walk_states(step)
    pix = -pixel_distance(render(walk), x_goal)  # (P, G)
    # per goal (G,): the best pixel score over each room's gripper grid (objects as reset leaves them)
    per_goal = {
        n: (-pixel_distance(render(grid_states(r)), x_goal)).max(0)
        for n, r in (("start", pg.START), ("object", pg.OBJECT))
    }
    best = {n: float(v.mean()) for n, v in per_goal.items()}
    return {
        "env_id": env_id,
        "object_floor": list(env.object_floor),
        "pixel_walk_mean": pix.mean(1).tolist(),
        "pixel_at_start_centre": float(pix[0].mean()),
        "pixel_at_object_entry": float(pix[first_object].mean()),
        "best_pixel_start_room": best["start"],
        "best_pixel_object_room": best["object"],
        "goals_nearer_object_room": int(np.sum(per_goal["object"] > per_goal["start"])),
    }


def measure(run_dir: pathlib.Path, step: float = 0.15) -> dict:
    from grimgep.envs import playground as pg
    from grimgep.imgep.buffer import latent_reward
    from grimgep.training import config as config_mod
    from grimgep.training import runs
    from grimgep.training.loop import Trainer

    cfg = config_mod.load(run_dir / runs.CONFIG)
    if "PlaygroundRGB" not in cfg.env_id:
        raise ValueError(f"{run_dir} is a run of {cfg.env_id}; this diagnostic reads PlaygroundRGB runs only")
    cfg = dataclasses.replace(cfg, device="cpu", goals_per_epoch=1)
    checkpoint = runs.load_checkpoint(run_dir, "cpu")
    trainer = Trainer(cfg, run_dir)
    try:
        trainer.load_state_dict(checkpoint)
        env = trainer.parts.tool_env
        render = lambda states: np.stack([env.render_state(s) for s in states])  # noqa: E731
        goals = env.test_states("object")
        walk, x, first_object = walk_states(step)
        x_goal, x_walk = render(goals), render(walk)  # (G, H, W, 3), (P, H, W, 3) uint8
        z_goal, z_walk = trainer.phases.encode(x_goal), trainer.phases.encode(x_walk)  # (G, L), (P, L)
        P, G = len(walk), len(goals)
        # (P, G): every walk point against every goal, as the reward sees them
        r = latent_reward(np.repeat(z_walk, G, 0), np.tile(z_goal, (P, 1))).reshape(P, G)
        with torch.no_grad():
            obs = torch.cat(
                [torch.from_numpy(np.repeat(z_walk, G, 0)), torch.from_numpy(np.tile(z_goal, (P, 1)))], 1
            )  # (P*G, 2L)
            act = trainer.parts.sac.act(obs, deterministic=True)  # (P*G, A)
            q = trainer.parts.sac.q(obs, act).min(0).values.float().numpy().reshape(P, G)
        act_x = act[:, 0].float().numpy().reshape(P, G)
        pix_walk = -pixel_distance(x_walk, x_goal)  # (P, G)
        best, best_pix = {}, {}
        for name, room in (("start", pg.START), ("object", pg.OBJECT)):
            images = render(grid_states(room))  # (N, H, W, 3)
            z = trainer.phases.encode(images)  # (N, L)
            rr = latent_reward(np.repeat(z, G, 0), np.tile(z_goal, (len(z), 1))).reshape(len(z), G)
            best[name] = float(rr.max(0).mean())  # the best position per goal, mean over goals
            best_pix[name] = float((-pixel_distance(images, x_goal)).max(0).mean())
        finals = []
        rollouts = trainer.parts.evaluation.rollouts
        n = rollouts.n
        for i in range(0, G, n):  # as Trainer.evaluate_set, keeping the final states
            chunk = goals[i : i + n]
            images = render(chunk + [chunk[-1]] * (n - len(chunk)))
            ep = rollouts.run(trainer.phases.goal_policy(images, True), np.arange(n) + 10_000)
            finals += ep.final_states[: len(chunk)]
        f_obj = np.stack([f.objects for f in finals])  # (G, 2, 2)
        g_obj = np.stack([g.objects for g in goals])  # (G, 2, 2)
        in_room = np.array([f.room == pg.OBJECT for f in finals])  # (G,)
        moved = np.any(np.abs(f_obj - pg.INITIAL_OBJECTS).max(-1) > pg.SUCCESS_TOLERANCE, axis=1)  # (G,)
        placed = (np.abs(f_obj - g_obj).max(-1) <= pg.SUCCESS_TOLERANCE) & in_room[:, None]  # (G, 2)
        cats = trainer.parts.truth.all_categories()  # (N,)
        per_episode = cats.reshape(trainer.parts.buffer.n_episodes, -1)  # (E, T+1)
        entered = np.any(per_episode == pg.CATEGORIES.index("object"), axis=1)  # (E,)
        return {
            "run": str(run_dir),
            "epoch": trainer.phases.epoch,
            "x": x.tolist(),
            "first_object_point": first_object,
            "reward_mean": r.mean(1).tolist(),
            "reward_min": r.min(1).tolist(),
            "reward_max": r.max(1).tolist(),
            "q_mean": q.mean(1).tolist(),
            "action_x_mean": act_x.mean(1).tolist(),
            "pixel_mean": pix_walk.mean(1).tolist(),
            "best_pixel_start_room": best_pix["start"],
            "best_pixel_object_room": best_pix["object"],
            "best_reward_start_room": best["start"],
            "best_reward_object_room": best["object"],
            "test_end_in_object_room": float(in_room.mean()),
            "test_object_moved": float(moved.mean()),
            "test_objects_in_place": float(placed.mean()),
            "test_success": float(np.mean(env.evaluate(goals, finals))),
            "buffer_room_share": {c: float(np.mean(cats == i)) for i, c in enumerate(pg.CATEGORIES)},
            "buffer_episodes_entering_object_room": float(entered.mean()),
            "buffer_episodes": int(trainer.parts.buffer.n_episodes),
        }
    finally:
        trainer.close()


def figure(results: list[dict], path: pathlib.Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, len(results), figsize=(4.2 * len(results), 10), squeeze=False, sharex=True)
    for j, res in enumerate(results):
        x, door = np.array(res["x"]), res["x"][res["first_object_point"]]
        label = f"{pathlib.Path(res['run']).parent.name}/{pathlib.Path(res['run']).name}, epoch {res['epoch']}"
        ax = axes[0, j]
        ax.fill_between(x, res["reward_min"], res["reward_max"], alpha=0.25, label="min-max over the 25 goals")
        ax.plot(x, res["reward_mean"], "o-", ms=3, label="mean")
        ax.set_title(label, fontsize=9)
        ax.set_ylabel("reward -||z(s)-z(g)||")
        axes[1, j].plot(x, res["pixel_mean"], "o-", ms=3, color="C2")
        axes[1, j].set_ylabel("pixels -||x(s)-x(g)||/255, mean")
        axes[2, j].plot(x, res["q_mean"], "o-", ms=3)
        axes[2, j].set_ylabel("min Q(s, pi(s,g), g), mean")
        axes[3, j].plot(x, res["action_x_mean"], "o-", ms=3)
        axes[3, j].axhline(0, color="k", lw=0.5)
        axes[3, j].set_ylabel("pi(s,g) x-action, mean")
        axes[3, j].set_xlabel("gripper x: Start centre 0, door shaded,\nObject centre 1.84")
        for ax in axes[:, j]:
            ax.axvspan(x[res["first_object_point"] - 1], door, color="grey", alpha=0.2)
        axes[0, j].legend(fontsize=7)
    fig.suptitle("Object-room test goals along the walk\nStart centre -> door -> Object centre", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def table(results: list[dict]) -> str:
    rows = [
        "| run | epoch | reward at Start-room centre | best in Start room | at Object-room entry | "
        "at Object-room centre | best in Object room | Q at Start centre | Q at Object centre | "
        "x-action at Start centre | pixels: best in Start room | pixels: best in Object room | "
        "buffer states in Object room | episodes entering it | test episodes ending in the Object room | "
        "an object moved | objects in place | success |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for res in results:
        k = res["first_object_point"]
        rows.append(
            f"| {pathlib.Path(res['run']).parent.name}/{pathlib.Path(res['run']).name} | {res['epoch']} "
            f"| {res['reward_mean'][0]:.2f} | {res['best_reward_start_room']:.2f} | {res['reward_mean'][k]:.2f} "
            f"| {res['reward_mean'][-1]:.2f} | {res['best_reward_object_room']:.2f} | {res['q_mean'][0]:.2f} "
            f"| {res['q_mean'][-1]:.2f} | {res['action_x_mean'][0]:+.2f} "
            f"| {res['best_pixel_start_room']:.2f} | {res['best_pixel_object_room']:.2f} "
            f"| {res['buffer_room_share']['object']:.3f} | {res['buffer_episodes_entering_object_room']:.3f} "
            f"| {res['test_end_in_object_room']:.2f} | {res['test_object_moved']:.2f} "
            f"| {res['test_objects_in_place']:.2f} | {res['test_success']:.2f} |"
        )
    return "\n".join(rows)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("runs", nargs="*", type=pathlib.Path, help="PlaygroundRGB run folders (copies of live runs)")
    p.add_argument("--out", type=pathlib.Path, help="folder for landscape.png and landscape.json")
    p.add_argument("--pixels", nargs="*", default=[], metavar="ENV_ID", help="the pixel rows alone, per env id")
    p.add_argument("--step", type=float, default=0.15, help="spacing of the walk's points (the env's max step)")
    args = p.parse_args()
    torch.set_num_threads(1)
    if args.pixels:
        import grimgep  # noqa: F401  (registers the env ids)

        print(
            "| env | Object floor | at Start centre | best in Start room | at Object entry | best in Object room "
            "| goals (of 25) nearer the Object room |\n|---|---|---:|---:|---:|---:|---:|"
        )
        for env_id in args.pixels:
            r = pixel_landscape(env_id, args.step)
            print(
                f"| {env_id} | {tuple(r['object_floor'])} | {r['pixel_at_start_centre']:.2f} "
                f"| {r['best_pixel_start_room']:.2f} | {r['pixel_at_object_entry']:.2f} "
                f"| {r['best_pixel_object_room']:.2f} | {r['goals_nearer_object_room']} |"
            )
    if not args.runs:
        return
    if args.out is None:
        p.error("--out is required with run folders")
    results = [measure(r, args.step) for r in args.runs]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "landscape.json").write_text(json.dumps(results, indent=1))
    figure(results, args.out / "landscape.png")
    print(table(results))


if __name__ == "__main__":
    main()
