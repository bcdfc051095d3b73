import numpy as np
import pytest

from deepflight.policy.replay import ReplayMemory


def frame(v):
    return np.full((84, 84), v, np.uint8)


def fill(mem, lane, episodes, start=0, crash_last=True):
    """Episodes of given lengths; frame value encodes (episode, step) so stacks can be checked."""
    v = start
    for ep, length in enumerate(episodes):
        mem.start_episode(lane, frame(v))
        for t in range(length):
            v += 1
            mem.add(lane, t % 9, float(t), crash_last and t == length - 1, frame(v))
        v += 1
    return v


def test_stacks_never_cross_an_episode_boundary_and_start_repeats_the_first_frame():
    mem = ReplayMemory(1000, lanes=1)
    fill(mem, 0, [2, 5])  # frames 0,1,2 | 3,4,5,6,7,8
    lane = np.zeros(2, np.int64)
    obs, act, ret, nxt, done, disc, *_ = mem._gather(lane, np.array([3, 4]))
    # slot 3 is the first frame of episode 2: its stack repeats it, never frame 2 of episode 1
    assert [int(f[0, 0]) for f in obs[0]] == [3, 3, 3, 3]
    assert [int(f[0, 0]) for f in obs[1]] == [3, 3, 3, 4]
    assert [int(f[0, 0]) for f in nxt[1]] == [3, 3, 4, 5]
    # the last frame of an episode is never sampled as an observation
    assert not mem.valid(np.array([0]), np.array([2]))[0] and not mem.valid(np.array([0]), np.array([8]))[0]
    for _ in range(50):
        o = mem.sample(32, np.random.default_rng()).obs
        for stack in o:
            vals = [int(f[0, 0]) for f in stack]
            assert all(b - a in (0, 1) for a, b in zip(vals, vals[1:]))
            assert not (min(vals) <= 2 < max(vals))  # never frames of both episodes


def test_crash_ends_bootstrapping_and_n_step_stops_at_episode_end():
    mem = ReplayMemory(1000, lanes=1, n_step=3, gamma=0.5)
    fill(mem, 0, [4])  # rewards 0,1,2,3; crash on the last step
    lane = np.zeros(3, np.int64)
    obs, act, ret, nxt, done, disc, *_ = mem._gather(lane, np.array([0, 1, 2]))
    assert ret[0] == pytest.approx(0 + 0.5 * 1 + 0.25 * 2) and not done[0] and disc[0] == pytest.approx(0.125)
    assert int(nxt[0][-1][0, 0]) == 3
    assert ret[2] == pytest.approx(2 + 0.5 * 3) and done[2] and disc[2] == 0.0  # crash inside the window
    mem2 = ReplayMemory(1000, lanes=1, n_step=3, gamma=0.5)
    fill(mem2, 0, [2], crash_last=False)  # time-limit end: bootstrap from the final frame
    _, _, ret, nxt, done, disc, *_ = mem2._gather(np.zeros(1, np.int64), np.array([0]))
    assert ret[0] == pytest.approx(0 + 0.5 * 1) and not done[0] and disc[0] == pytest.approx(0.25)
    assert int(nxt[0][-1][0, 0]) == 2


def test_ring_wrap_never_serves_overwritten_frames():
    mem = ReplayMemory(20, lanes=1)
    fill(mem, 0, [30])  # one long episode, the ring wrapped
    head = int(mem.head[0])
    oldest = np.arange(20)[(np.arange(20) - head) % 20 < 3]
    assert not mem.valid(np.zeros(3, np.int64), oldest).any()
    for _ in range(20):
        batch = mem.sample(8, np.random.default_rng())
        o, n = batch.obs, batch.next_obs
        for stack in np.concatenate([o, n]):
            vals = [int(f[0, 0]) for f in stack]
            assert vals == list(range(vals[0], vals[0] + 4))  # four consecutive frames, none stale


def test_lanes_keep_environments_apart():
    mem = ReplayMemory(200, lanes=2)
    fill(mem, 0, [10], start=0)
    fill(mem, 1, [10], start=100)
    for _ in range(20):
        o = mem.sample(16, np.random.default_rng()).obs
        for stack in o:
            vals = [int(f[0, 0]) for f in stack]
            assert max(vals) < 100 or min(vals) >= 100


def test_memory_is_within_1_1x_of_the_raw_frames():
    mem = ReplayMemory(10_000, lanes=2)
    assert mem.nbytes <= 1.1 * 10_000 * 84 * 84


def test_demonstration_flags_travel_with_their_transitions_and_old_saves_have_none():
    mem = ReplayMemory(100, lanes=1)
    mem.start_episode(0, np.full((84, 84), 0, np.uint8))
    for t in range(1, 9):
        mem.add(0, t % 9, 0.25, False, np.full((84, 84), t, np.uint8), demo=t % 2 == 0)
    b = mem._gather(np.zeros(8, np.int64), np.arange(8))
    obs, act, demo = b.obs, b.action, b.demo
    assert demo.tolist() == [t % 2 == 0 for t in range(1, 9)]
    old = {k: v for k, v in mem.state_dict().items() if k != "demo"}  # a replay.npz saved before demo flags
    again = ReplayMemory(100, lanes=1)
    again.load_state_dict(old)
    assert not again.demo.any() and np.array_equal(again.frames, mem.frames)


def test_planner_labels_travel_with_their_transitions_and_old_saves_have_none():
    mem = ReplayMemory(100, lanes=1)
    mem.start_episode(0, np.full((84, 84), 0, np.uint8))
    for t in range(1, 9):
        mem.add(0, t % 9, 0.25, False, np.full((84, 84), t, np.uint8), label=(t * 5) % 9)
    label = mem._gather(np.zeros(8, np.int64), np.arange(8)).label
    assert label.tolist() == [(t * 5) % 9 for t in range(1, 9)]
    assert mem.label[0, 8] == -1  # the episode's last frame: no step, no label
    old = {k: v for k, v in mem.state_dict().items() if k != "label"}  # a replay.npz saved before labels
    again = ReplayMemory(100, lanes=1)
    again.label[...] = 3
    again.load_state_dict(old)
    assert (again.label == -1).all() and np.array_equal(again.action, mem.action)
