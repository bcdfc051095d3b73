import json
import os
from dataclasses import replace

import numpy as np
import pytest
import torch

from deepflight.cli import main
from deepflight.policy.train import Trainer, epsilon, preset


def tiny(**kw):
    base = dict(total_steps=120, learning_starts=40, buffer_size=1000, batch_size=8, train_freq=4,
                target_update=50, eval_every=10_000, eval_episodes=0, checkpoint_every=60, log_every=20, envs=2)
    base.update(kw)
    return preset("fast", **base)


def warm_up_run(out_dir, record, **settings):
    """(replay memory, [record(actions, result) per step]) of a one-lane run of warm-up steps
    only (uniform random actions: the same episodes whatever the learning-only settings)."""
    t = Trainer(tiny(learning_starts=1000, envs=1, **settings), str(out_dir), progress=False)
    recorded, step = [], t.pool.step
    t.pool.step = lambda actions: [recorded.append(record(actions, res)) or res for res in step(actions)]
    try:
        t.train()
        return t.memory, recorded
    finally:
        t.close()


def test_loss_decreases_on_a_fixed_batch(tmp_path):
    t = Trainer(tiny(), str(tmp_path), progress=False)
    try:
        t.train(until=60)
        batch = t.memory.sample(16, np.random.default_rng(0))
        t.memory.sample = lambda *a, **k: batch  # always the same batch
        losses = [t._update() for _ in range(40)]
        assert np.mean(losses[-5:]) < 0.5 * np.mean(losses[:5])
    finally:
        t.close()


def test_target_network_is_copied_on_schedule(tmp_path):
    t = Trainer(tiny(total_steps=100), str(tmp_path), progress=False)
    try:
        t.train(until=48)  # learning since 40, no copy yet (every 50)
        assert any(not torch.equal(a, b) for a, b in zip(t.q.state_dict().values(), t.target.state_dict().values()))
        t.train(until=50)
        assert all(torch.equal(a, b) for a, b in zip(t.q.state_dict().values(), t.target.state_dict().values()))
    finally:
        t.close()


@pytest.mark.parametrize("ema_decay", [0.0, 0.75])  # with Polyak averaging, both networks resume
def test_resume_continues_bit_for_bit(tmp_path, ema_decay):
    straight = Trainer(tiny(ema_decay=ema_decay), str(tmp_path / "a"), progress=False)
    straight.train()
    straight.close()
    first = Trainer(tiny(ema_decay=ema_decay), str(tmp_path / "b"), progress=False)
    first.train(until=60)  # checkpoint at 60
    first.close()
    resumed = Trainer(tiny(ema_decay=ema_decay), str(tmp_path / "b"), progress=False)
    resumed.load()
    assert resumed.step == 60
    resumed.train()
    resumed.close()
    for x, y in ((straight.q, resumed.q), (straight.network, resumed.network)):
        for a, b in zip(x.state_dict().values(), y.state_dict().values()):
            assert torch.equal(a, b)
    assert straight.updates == resumed.updates and straight.episodes == resumed.episodes
    assert np.array_equal(straight.memory.frames, resumed.memory.frames)


def test_a_stop_request_mid_round_ends_the_round_saves_and_resumes_bit_for_bit(tmp_path):
    import signal

    from deepflight.cli.train import _stop_handler

    straight = Trainer(tiny(), str(tmp_path / "a"), progress=False)
    straight.train()
    straight.close()
    stopped = Trainer(tiny(), str(tmp_path / "b"), progress=False)
    step, calls = stopped.pool.step, []

    def step_and_signal(actions):  # the signal lands while the round's lanes are being stepped
        calls.append(1)
        if len(calls) == 37:
            _stop_handler(stopped)(signal.SIGTERM, None)
        return step(actions)
    stopped.pool.step = step_and_signal
    stopped.train()
    stopped.close()
    assert stopped.step == 74  # the round in flight was finished: 37 rounds of 2 lanes
    resumed = Trainer(tiny(), str(tmp_path / "b"), progress=False)
    resumed.load()
    assert resumed.step == 74
    resumed.train()
    resumed.close()
    for a, b in zip(straight.network.state_dict().values(), resumed.network.state_dict().values()):
        assert torch.equal(a, b)
    assert straight.updates == resumed.updates and straight.episodes == resumed.episodes
    # a second signal does not wait for the round: it interrupts at once
    with pytest.raises(KeyboardInterrupt):
        _stop_handler(stopped)(signal.SIGINT, None)


@pytest.mark.parametrize("pool", ["processes", "ray"])
def test_worker_processes_give_the_same_run_as_in_process_envs(pool, tmp_path, request):
    env_pool = None
    if pool == "ray":  # the lanes in two Ray actors (train --ray) instead of two worker processes
        request.getfixturevalue("ray_local")
        from deepflight.scale.envpool import RayPool

        def env_pool(configs):
            return RayPool(configs, 2)
    runs = []
    for workers in (0, 2):
        t = Trainer(tiny(total_steps=80), str(tmp_path / f"w{workers}"), progress=False, env_workers=workers,
                    env_pool=env_pool if workers else None)
        try:
            t.train()
        finally:
            t.close()
        runs.append(t)
    a, b = runs
    assert a.updates == b.updates > 0 and a.episodes == b.episodes
    assert all(torch.equal(x, y) for x, y in zip(a.q.state_dict().values(), b.q.state_dict().values()))
    assert np.array_equal(a.memory.frames, b.memory.frames)


def test_a_lane_actor_killed_mid_episode_is_restarted_and_the_run_stays_the_same(tmp_path, ray_local):
    from deepflight.scale.envpool import RayPool

    runs = []
    for kill in (False, True):
        pools = []
        t = Trainer(tiny(total_steps=80), str(tmp_path / f"k{kill}"), progress=False,
                    env_pool=lambda configs: pools.append(RayPool(configs, 2)) or pools[-1])
        try:
            t.train(until=30)
            if kill:
                assert any(lane.actions for lane in t.lanes)  # mid-episode
                ray_local.kill(pools[0]._actors[0], no_restart=True)  # its process ends, as a crash would
            t.train()
        finally:
            t.close()
        runs.append((t, pools[0].restarts))
    (a, _), (b, restarts) = runs
    assert restarts == 1
    assert a.updates == b.updates > 0 and a.episodes == b.episodes
    assert all(torch.equal(x, y) for x, y in zip(a.q.state_dict().values(), b.q.state_dict().values()))
    assert np.array_equal(a.memory.frames, b.memory.frames)


def test_epsilon_schedule():
    cfg = preset("paper")
    assert epsilon(cfg, 0) == 1.0 and epsilon(cfg, 500_000) == pytest.approx(0.55)
    assert epsilon(cfg, 1_000_000) == pytest.approx(0.1) and epsilon(cfg, 2_000_000) == pytest.approx(0.1)


def test_paper_preset_is_spec_section_2():
    c = preset("paper")
    assert (c.batch_size, c.target_update, c.train_freq, c.learning_rate, c.buffer_size) == (32, 10_000, 4, 1e-4, 1_000_000)
    assert (c.eps_start, c.eps_end, c.eps_decay_steps, c.learning_starts, c.total_steps) == (1.0, 0.1, 1_000_000, 50_000, 1_400_000)
    assert not c.double_dqn and c.n_step == 1 and c.gamma == 0.99


def test_train_command_logs_checkpoints_and_resume(tmp_path, capsys):
    out = str(tmp_path / "run")
    small = ["--buffer", "2000", "--no-progress"]
    assert main(["train", "--preset", "fast", "--steps", "40", "--out", out, *small]) == 0
    assert os.path.exists(os.path.join(out, "checkpoint.pt"))
    from deepflight.common.modelfile import model_record, read_record

    assert read_record(os.path.join(out, "checkpoint.pt")) == model_record()  # what export copies into its files
    assert torch.load(os.path.join(out, "checkpoint.pt"), weights_only=False)["record"] == model_record()
    rows = [json.loads(line) for line in open(os.path.join(out, "metrics.jsonl"))]
    assert rows[-1]["step"] == 40 and rows[-1]["kind"] == "train"
    assert os.listdir(os.path.join(out, "tb"))  # TensorBoard event files
    # a second start without --resume refuses to clobber the run
    assert main(["train", "--preset", "fast", "--steps", "40", "--out", out]) == 2
    assert "--resume" in capsys.readouterr().err
    assert main(["train", "--preset", "fast", "--steps", "60", "--out", out, "--resume", *small]) == 0
    assert json.loads(open(os.path.join(out, "metrics.jsonl")).readlines()[-1])["step"] == 60


@pytest.mark.parametrize("argv, match", [
    (["--preset", "turbo"], "unknown preset"),
    (["--device", "tpu"], "device"),
    (["--envs", "0"], "envs"),
    (["--resume"], "no checkpoint"),
])
def test_bad_train_arguments(argv, match, tmp_path, capsys):
    assert main(["train", "--out", str(tmp_path / "r"), "--buffer", "2000", *argv]) == 2
    assert match in capsys.readouterr().err
    assert not os.path.exists(tmp_path / "r" / "checkpoint.pt")


def test_eval_curves_from_a_run_directory(tmp_path, capsys):
    out = str(tmp_path / "run")
    assert main(["train", "--preset", "fast", "--steps", "60", "--out", out, "--buffer", "2000", "--no-progress"]) == 0
    with open(os.path.join(out, "metrics.jsonl"), "a") as f:  # an episode's worth of train and test rows
        f.write(json.dumps({"step": 60, "kind": "train", "return": -5.0, "length": 30, "avoidance": 0.5}) + "\n")
        f.write(json.dumps({"step": 60, "kind": "validation", "return": -3.0, "length": 40, "avoidance": 0.6,
                            "distance_m": 4.0}) + "\n")
    assert main(["eval", "--curves", out]) == 0  # curves only: no evaluation runs
    png = os.path.join(out, "curves.png")
    assert os.path.getsize(png) > 10_000 and "encountered" not in capsys.readouterr().out
    assert main(["eval", "--curves", str(tmp_path)]) == 2


def test_alive_bonus_is_added_to_every_transition_but_a_crash(tmp_path):
    # All steps are warm-up (uniform random, same seed), so both runs fly the same episodes.
    runs = {}
    for bonus in (0.0, 1.5):
        t = Trainer(tiny(total_steps=200, learning_starts=1000, alive_bonus=bonus), str(tmp_path / str(bonus)),
                    progress=False)
        try:
            t.train()
            runs[bonus] = t.memory
        finally:
            t.close()
    plain, shaped = runs[0.0], runs[1.5]
    stored = plain.has_next
    assert np.array_equal(stored, shaped.has_next) and plain.terminal.any()  # crashes happened
    crash, alive = stored & plain.terminal, stored & ~plain.terminal
    assert np.array_equal(shaped.reward[crash], plain.reward[crash])
    assert np.allclose(shaped.reward[alive], plain.reward[alive] + 1.5)


def test_init_from_starts_from_the_checkpoint_and_warms_up_with_it(tmp_path):
    src = Trainer(tiny(total_steps=60), str(tmp_path / "src"), progress=False)
    try:
        src.train()  # learned from step 40: weights differ from a fresh seed-0 network
    finally:
        src.close()
    ckpt = str(tmp_path / "src" / "checkpoint.pt")
    t = Trainer(tiny(init_from=ckpt, eps_start=0.0, eps_end=0.0, learning_starts=1000), str(tmp_path / "ft"),
                progress=False)
    try:
        for name, w in src.q.state_dict().items():
            assert torch.equal(t.q.state_dict()[name], w) and torch.equal(t.target.state_dict()[name], w)
        t.train(until=2)  # lanes started
        with torch.no_grad():
            greedy = t.q(t._frames(np.stack(t.obs))).argmax(1).tolist()
        assert t._act()[0] == greedy  # warm-up flies the loaded policy (ε = 0), not uniform random actions
    finally:
        t.close()


def test_set_overrides_reach_the_run_config(tmp_path):
    out = tmp_path / "r"
    assert main(["train", "--out", str(out), "--buffer", "2000", "--steps", "30", "--no-progress",
                 "--set", "learning_starts=10", "--set", "eval_episodes=0", "--set", "double_dqn=false",
                 "--set", "alive_bonus=0.5"]) == 0
    cfg = torch.load(out / "checkpoint.pt", weights_only=False)["config"]
    assert (cfg["learning_starts"], cfg["double_dqn"], cfg["alive_bonus"]) == (10, False, 0.5)


@pytest.mark.parametrize("argv, match", [
    (["--set", "warp=9"], "not a training setting"),
    (["--set", "eps_start"], "KEY=VALUE"),
    (["--set", "n_step=two"], "not a valid int"),
    (["--set", "double_dqn=maybe"], "not a valid bool"),
    (["--set", "device=cuda"], "use --device"),
    (["--set", "alive_bonus=-1"], "alive_bonus"),
    (["--init-from", "missing.pt"], "no such file"),
])
def test_bad_overrides(argv, match, tmp_path, capsys):
    assert main(["train", "--out", str(tmp_path / "r"), "--buffer", "2000", *argv]) == 2
    assert match in capsys.readouterr().err
    assert not os.path.exists(tmp_path / "r")


def test_init_from_a_file_that_is_not_a_checkpoint(tmp_path, capsys):
    bad = tmp_path / "weights.pt"
    bad.write_bytes(b"not a checkpoint")
    assert main(["train", "--out", str(tmp_path / "r"), "--buffer", "2000", "--init-from", str(bad)]) == 2
    assert "not a readable checkpoint" in capsys.readouterr().err
    assert not os.path.exists(tmp_path / "r" / "checkpoint.pt")


def test_progress_bonus_pays_the_metres_gained_away_from_the_start(tmp_path):
    runs = {bonus: warm_up_run(tmp_path / str(bonus), lambda actions, res: res[4]["displacement_m"],
                               total_steps=150, progress_bonus=bonus) for bonus in (0.0, 1.5)}
    (plain, disp), (shaped, _) = runs[0.0], runs[1.5]
    stored = np.flatnonzero(plain.has_next[0])
    assert len(stored) == len(disp)
    prev = 0.0
    for slot, d in zip(stored, disp):  # one episode after another; a new one starts from 0 m
        gain = 0.0 if plain.terminal[0, slot] else 1.5 * (d - prev) / 0.1
        assert shaped.reward[0, slot] == pytest.approx(plain.reward[0, slot] + gain, abs=1e-4)
        prev = 0.0 if plain.terminal[0, slot] or not plain.has_next[0, (slot + 1) % plain.lane_capacity] else d
    assert max(disp) > 1.0


def test_demonstration_episodes_fly_the_planner_and_are_marked(tmp_path):
    from deepflight.sim.expert import PrivilegedPlanner

    planner = PrivilegedPlanner()
    # the dense forest: random warm-up flights there crash within 40 steps, so episodes end
    t = Trainer(tiny(total_steps=80, learning_starts=40, expert_fraction=1.0, eps_start=0.0, eps_end=0.0,
                     init_from="", forests="dense"), str(tmp_path), progress=False)
    try:
        t.train(until=40)  # warm-up: uniform random, nothing marked
        assert not t.memory.demo.any()
        t.train(until=42)
        env = t.pool._lanes.envs[0]
        want = planner.act_in(env)
        actions, demo, labels = t._act()
        assert demo == [True, True] and actions[0] == want and labels == [-1, -1]
        t.train()
        marked = t.memory.demo & t.memory.has_next
        assert marked.sum() >= 30 and t.demonstrations + t.episodes > 0
        batch = t.memory.sample(32, np.random.default_rng(1))
        assert batch.demo.any() and (batch.label == -1).all()
    finally:
        t.close()


def test_margin_loss_raises_the_demonstrated_action(tmp_path):
    t = Trainer(tiny(expert_fraction=1.0, eps_start=0.0, eps_end=0.0, learning_rate=1e-3), str(tmp_path),
                progress=False)
    try:
        t.train(until=60)
        batch = t.memory.sample(16, np.random.default_rng(0))
        obs, act = batch.obs, batch.action
        batch.demo[:] = True
        t.cfg = replace(t.cfg, expert_weight=5.0)
        t.memory.sample = lambda *a, **k: batch
        for _ in range(60):
            t._update()
        with torch.no_grad():
            chosen = t.q(t._frames(obs)).argmax(1).numpy()
        assert (chosen == act).mean() >= 0.9
    finally:
        t.close()


def test_planner_labels_every_state_the_lanes_fly_whoever_chose_the_action(tmp_path):
    from deepflight.sim.expert import PrivilegedPlanner

    planner = PrivilegedPlanner(seen_frames=4)
    # ε = 1: every action is random, and still each state gets the camera-limited planner's action
    t = Trainer(tiny(total_steps=80, learning_starts=40, eps_start=1.0, eps_end=1.0, forests="dense",
                     expert_label_weight=1.0, expert_seen_frames=4), str(tmp_path), progress=False)
    try:
        t.train(until=40)
        envs = t.pool._lanes.envs
        want = [planner.act_in(envs[0]), planner.act_in(envs[1])]
        actions, demo, labels = t._act()
        assert labels == want and demo == [False, False]
        t.train()
        stepped = t.memory.has_next
        assert (t.memory.label[stepped] >= 0).all() and (t.memory.label[~stepped] == -1).all()
        assert (t.memory.label[stepped] != t.memory.action[stepped]).any()  # labels are not the random actions
        batch = t.memory.sample(32, np.random.default_rng(1))
        assert (batch.label >= 0).all() and not batch.demo.any()
    finally:
        t.close()


def test_label_loss_raises_the_planners_action_not_the_flown_one(tmp_path):
    t = Trainer(tiny(eps_start=1.0, eps_end=1.0, learning_rate=1e-3), str(tmp_path), progress=False)
    try:
        t.train(until=60)
        batch = t.memory.sample(16, np.random.default_rng(0))
        obs, act = batch.obs, batch.action
        label = (act + 1 + np.arange(16) % 7) % 9  # never the flown action
        batch = batch._replace(label=label)
        t.memory.sample = lambda *a, **k: batch
        with torch.no_grad():
            before = (t.q(t._frames(obs)).argmax(1).numpy() == label).mean()
        t.cfg = replace(t.cfg, expert_label_weight=5.0)
        for _ in range(60):
            t._update()
        with torch.no_grad():
            chosen = t.q(t._frames(obs)).argmax(1).numpy()
        assert (chosen == label).mean() >= 0.9 > before
    finally:
        t.close()


def test_curves_chain_the_stages_of_one_model(tmp_path, capsys):
    from deepflight.policy.curves import chained_metrics

    for name, last in (("fast", 300), ("finetune", 200)):
        (tmp_path / name).mkdir()
        rows = [{"step": s, "kind": "train", "return": -1.0, "length": 50.0, "avoidance": 0.5}
                for s in range(100, last + 1, 100)]
        rows.append({"step": last, "kind": "validation", "return": -2.0, "length": 60.0, "avoidance": 0.6,
                     "distance_m": 6.0})
        (tmp_path / name / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    runs = [str(tmp_path / "fast"), str(tmp_path / "finetune")]
    rows, stages = chained_metrics(runs)
    assert stages == [(0, "fast"), (300, "finetune")]
    assert [r["step"] for r in rows if r["kind"] == "validation"] == [300, 500]
    out = tmp_path / "both.png"
    assert main(["eval", "--curves", *runs, "--curves-out", str(out)]) == 0
    assert out.stat().st_size > 10_000
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "metrics.jsonl").write_text("")
    assert main(["eval", "--curves", str(tmp_path / "empty")]) == 2
    assert "no episodes yet" in capsys.readouterr().err


def test_curves_draw_one_test_line_per_forest():
    from deepflight.policy.curves import validation_by_forest

    rows = [{"step": 10, "kind": "validation", "avoidance": 0.8},  # before the named forests: dense
            {"step": 20, "kind": "train", "avoidance": 0.5},
            {"step": 30, "kind": "validation", "forest": "paper", "avoidance": 0.9},
            {"step": 30, "kind": "validation", "forest": "dense", "avoidance": 0.7}]
    by = validation_by_forest(rows)
    assert list(by) == ["dense", "paper"]
    assert [r["step"] for r in by["dense"]] == [10, 30] and [r["avoidance"] for r in by["paper"]] == [0.9]


def test_worker_pools_give_the_planners_actions_of_in_process_envs():
    from deepflight.policy.envpool import make_pool
    from deepflight.sim.config import FORESTS, EnvConfig

    # one lane in each forest: the workers get each lane's own config
    configs = [EnvConfig(), EnvConfig(forest=FORESTS["dense"])]
    local, workers = make_pool(configs, 0), make_pool(configs, 2)
    try:
        for pool in (local, workers):
            pool.reset(0, 11)
            pool.reset(1, 12)
            pool.step([4, 6])
        for seen in (0, 4):
            assert local.expert_actions([0, 1], seen) == workers.expert_actions([0, 1], seen)
            assert workers.expert_actions([1], seen) == local.expert_actions([1], seen)
    finally:
        local.close()
        workers.close()


def test_average_writes_the_mean_network_and_refuses_mismatched_or_bad_files(tmp_path, capsys):
    import torch

    from deepflight.policy.checkpoint import load_checkpoint, load_qnetwork, save_checkpoint
    from deepflight.policy.network import QNetwork

    paths = []
    for i in range(3):
        torch.manual_seed(i)
        p = tmp_path / f"step_{i}.pt"
        save_checkpoint(str(p), {"model": QNetwork().state_dict(), "n_actions": 9, "in_channels": 4, "step": i,
                                 "optimizer": {"big": 1}})
        paths.append(str(p))
    out = tmp_path / "avg.pt"
    assert main(["average", *paths, "--out", str(out)]) == 0
    nets = [load_qnetwork(p).state_dict() for p in paths]
    avg = load_qnetwork(str(out)).state_dict()
    for k in avg:
        torch.testing.assert_close(avg[k], (nets[0][k] + nets[1][k] + nets[2][k]) / 3, rtol=1e-6, atol=1e-7)
    st = load_checkpoint(str(out))
    assert [a["step"] for a in st["averaged_from"]] == [0, 1, 2] and "optimizer" not in st
    other = tmp_path / "other.pt"
    save_checkpoint(str(other), {"model": QNetwork(n_actions=5).state_dict(), "n_actions": 5, "in_channels": 4})
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    from deepflight.common.modelfile import model_record

    faster = tmp_path / "faster.pt"  # the same network, trained for another forward speed
    save_checkpoint(str(faster), {"model": QNetwork().state_dict(), "n_actions": 9, "in_channels": 4,
                                  "record": model_record(forward_m_s=2.0)})
    for bad, why in (([paths[0], str(other)], "differs in shape"), ([str(tmp_path / "junk.pt")], "not a readable"),
                     ([paths[0], str(faster)], "its record (action table and observation) differs"),
                     ([paths[0], str(out)], "one of the checkpoints")):
        target = str(out) if why == "one of the checkpoints" else str(tmp_path / "never.pt")
        assert main(["average", *bad, "--out", target]) == 2
        assert why in capsys.readouterr().err
    assert not (tmp_path / "never.pt").exists()


def test_sigterm_saves_the_run_like_ctrl_c_and_it_resumes(tmp_path):
    # run as python -m, as a KeyboardInterrupt raised by the signal would once end it by SIGINT
    # (exit -2) after saving: see deepflight/cli/train.py, _stop_handler
    import signal
    import subprocess
    import sys
    import time

    import torch

    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "deepflight.cli", "train", "--out", str(run), "--steps", "100000", "--no-progress",
           "--set", "learning_starts=50", "--set", "buffer_size=2000", "--set", "eval_episodes=0",
           "--set", "log_every=20", "--set", "checkpoint_every=100000"]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not (run / "metrics.jsonl").exists() or (run / "metrics.jsonl").stat().st_size == 0:
            assert time.monotonic() < deadline and proc.poll() is None
            time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        err = proc.communicate(timeout=60)[1]
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert "saved. Continue with --resume" in err
    step = torch.load(run / "checkpoint.pt", weights_only=False)["step"]
    assert step >= 20 and (run / "replay.npz").exists()
    res = subprocess.run(cmd[:7] + [str(step + 10)] + cmd[8:] + ["--resume"], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    assert torch.load(run / "checkpoint.pt", weights_only=False)["step"] >= step + 10


def test_polyak_averaging_moves_the_run_network_after_each_update(tmp_path):
    from deepflight.policy.checkpoint import load_qnetwork

    d = 0.75
    t = Trainer(tiny(ema_decay=d), str(tmp_path / "a"), progress=False)
    t.train(until=38)  # fills the replay; the first update comes at learning_starts (40)
    assert all(torch.equal(a, b) for a, b in zip(t.ema.parameters(), t.q.parameters()))
    before = [p.detach().clone() for p in t.ema.parameters()]
    t._update()
    for avg, old, new in zip(t.ema.parameters(), before, t.q.parameters()):
        assert not torch.equal(old, new)  # the online network moved...
        assert torch.allclose(avg, d * old + (1 - d) * new, atol=1e-7)  # ...and the average a quarter of the way
    # a checkpoint's network is the averaged one; the online one travels beside it
    t.train(until=60)
    t.close()
    net = load_qnetwork(str(tmp_path / "a" / "checkpoint.pt"))
    assert all(torch.equal(a, b) for a, b in zip(net.state_dict().values(), t.ema.state_dict().values()))
    assert not all(torch.equal(a, b) for a, b in zip(net.state_dict().values(), t.q.state_dict().values()))


class Flown(Exception):
    """Raised by :func:`validation_spy`'s stand-in for the validation policy."""


@pytest.fixture
def validation_spy(monkeypatch):
    """What validation would fly: (state dict, EnvConfig) per forest; it stops with Flown."""
    import deepflight.policy.train as tr

    flown = []

    def factory(state, env_config):
        flown.append((state, env_config))
        raise Flown

    monkeypatch.setattr(tr, "_GreedyFactory", factory)
    return flown


def test_validation_flies_the_averaged_network(tmp_path, validation_spy):
    t = Trainer(tiny(ema_decay=0.5), str(tmp_path), progress=False)
    t.train(until=48)
    with pytest.raises(Flown):
        t.validate()
    t.close()
    flown = [state for state, _ in validation_spy]
    assert flown and all(torch.equal(flown[0][k], v) for k, v in t.ema.state_dict().items())
    assert not all(torch.equal(flown[0][k], v) for k, v in t.q.state_dict().items())


def test_ema_decay_out_of_range_is_refused():
    with pytest.raises(ValueError, match="ema_decay"):
        tiny(ema_decay=1.0)


def test_episode_steps_truncates_training_episodes_but_not_validation(tmp_path, validation_spy):
    t = Trainer(tiny(total_steps=200, learning_starts=1000, episode_steps=15), str(tmp_path), progress=False)
    try:
        t.train()
        lengths = [(length, crashed) for _, length, crashed, _ in t.recent]
        assert len(lengths) >= 10 and all(n <= 15 for n, _ in lengths)
        truncated = [n for n, crashed in lengths if not crashed]
        assert truncated and set(truncated) == {15}
        # a truncated end is no crash in the replay: its last step still bootstraps
        assert t.memory.terminal[t.memory.has_next].sum() == sum(c for _, c in lengths)
        with pytest.raises(Flown):
            t.validate()
        assert [env_config.max_steps for _, env_config in validation_spy] == [1000]  # whole episodes
    finally:
        t.close()
    with pytest.raises(ValueError, match="episode_steps"):
        tiny(episode_steps=-1)


def test_turn_change_penalty_charges_each_change_of_the_yaw_rate_command(tmp_path):
    # All steps are warm-up (uniform random, same seed), so both runs fly the same episodes.
    runs = {penalty: warm_up_run(tmp_path / str(penalty), lambda actions, res: (actions[0], res[2] or res[3]),
                                 total_steps=300, forests="dense", turn_change_penalty=penalty)
            for penalty in (0.0, 0.8)}
    (plain, flown), (shaped, _) = runs[0.0], runs[0.8]
    stored = np.flatnonzero(plain.has_next[0])
    assert len(stored) == len(flown) and plain.terminal[0, stored].any()  # crashes happened
    before, changes = 4, 0
    for slot, (action, ended) in zip(stored, flown):
        charge = 0.0 if plain.terminal[0, slot] else 0.8 * abs(action - before) / 8
        assert shaped.reward[0, slot] == pytest.approx(plain.reward[0, slot] - charge, abs=1e-4)
        changes += charge > 0
        before = 4 if ended else action  # a new episode starts flying straight
    assert changes > 200


def test_turn_change_penalty_out_of_range_is_refused():
    with pytest.raises(ValueError, match="turn_change_penalty"):
        preset("finetune", turn_change_penalty=-0.1)


def test_advantage_learning_lowers_each_target_by_the_gap_to_the_best_action(tmp_path):
    t = Trainer(tiny(advantage_learning=0.5, double_dqn=False), str(tmp_path), progress=False)
    try:
        t.train(until=60)
        b = t.memory.sample(32, np.random.default_rng(0))
        x, x_next = t._frames(b.obs), t._frames(b.next_obs)
        act_t, ret_t, disc_t = torch.as_tensor(b.action), torch.as_tensor(b.ret), torch.as_tensor(b.discount)
        with torch.no_grad():
            q_target = t.target(x)
            expected_plain = ret_t + disc_t * t.target(x_next).max(1).values
        gap = q_target.max(1).values - q_target.gather(1, act_t[:, None]).squeeze(1)
        shaped = t._td_targets(x, act_t, ret_t, x_next, disc_t)
        t.cfg = replace(t.cfg, advantage_learning=0.0)
        plain = t._td_targets(x, act_t, ret_t, x_next, disc_t)
        assert torch.allclose(plain, expected_plain, atol=1e-5)
        assert torch.allclose(shaped, plain - 0.5 * gap, atol=1e-5)
        greedy = act_t == q_target.argmax(1)
        assert greedy.any() and (~greedy).any()  # both kinds of sample are in the batch
        assert torch.equal(shaped[greedy], plain[greedy]) and (shaped[~greedy] < plain[~greedy]).all()
    finally:
        t.close()


def test_advantage_learning_out_of_range_is_refused():
    for bad in (-0.1, 1.0):
        with pytest.raises(ValueError, match="advantage_learning"):
            preset("finetune", advantage_learning=bad)
