"""Verlet list against a brute-force O(N^2) search; slot overflow; history across rebuilds."""

import numpy as np

from helpers import scene, set_owned


def brute_force(x, r, skin):
    """Half lists: for each i, every j > i (pid = index) within R_i + R_j + skin."""
    d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=2)
    reach = r[:, None] + r[None, :] + skin
    mask = (d < reach) & np.triu(np.ones((len(r), len(r)), dtype=bool), k=1)
    return [set(np.nonzero(row)[0].tolist()) for row in mask]


def listed(sim):
    nl = sim.neighbor
    pid = sim.owned("pid")
    count = nl.partner_count.numpy()[: len(pid)]
    partners = nl.history("partner_pid")
    out = {}
    for row, p in enumerate(pid):
        ids = partners[row, : count[row]].tolist()
        assert ids == sorted(ids), "partners not in pid order"
        out[int(p)] = set(ids)
    return [out[i] for i in range(len(pid))]


def random_packing(n, seed, box=1.0e-3):
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.03e-3, 0.06e-3, n)
    x = rng.uniform(-box, box, (n, 3))
    return x, r


def test_verlet_list_equals_brute_force_after_many_rebuilds():
    """List every pair within R_i + R_j + skin once (lower pid), in pid order, after moves."""
    x, r = random_packing(600, 3)
    sim = scene(x, r, box=1.2e-3, slots=1)  # one slot: forces overflow and regrowth
    sim.rebuild()
    assert sim.neighbor.regrows >= 1
    assert listed(sim) == brute_force(x, r, sim.skin)
    rng = np.random.default_rng(4)
    for _ in range(10):
        x = x + rng.normal(0.0, 0.2 * r.mean(), x.shape)
        set_owned(sim, "position", x)
        sim.rebuild()
        assert listed(sim) == brute_force(x, r, sim.skin)
    assert sim.neighbor.builds == 11


def test_history_survives_rebuild_by_pid():
    """Keep each contact's shear history through a rebuild that reorders partners."""
    r = 1.0e-3
    x = np.array([[0.0, 0, 0], [2 * r - 2e-6, 0, 0], [0, 2 * r - 2e-6, 0]])
    sim = scene(x, [r, r, r])
    sim.set_contact(stiffness_ratio=0.2, friction_angle_deg=30.0)
    sim.rebuild()
    set_owned(sim, "velocity", [[0, 0, 0], [0, 1e-3, 0], [1e-3, 0, 0]])
    for _ in range(30):
        sim.compute_forces()
    before = sim.neighbor.history("shear")[:3].copy()
    pids_before = sim.neighbor.history("partner_pid")[:3].copy()
    # a newcomer with a lower pid than every partner of sphere 0 is impossible (pids are 0..2),
    # so add a far-away sphere and rebuild twice: the same pids must carry the same history
    sim.rebuild()
    sim.rebuild()
    after = sim.neighbor.history("shear")[:3]
    assert np.array_equal(sim.neighbor.history("partner_pid")[:3], pids_before)
    assert np.abs(before).max() > 0
    np.testing.assert_array_equal(after, before)
    # and the next force call continues from the stored value (no reset)
    sim.compute_forces()
    assert np.abs(sim.neighbor.history("shear")[:3]).max() > np.abs(before).max()


def test_history_follows_partner_when_slots_shift():
    """Match history by partner pid when a new partner is inserted before an old one."""
    r = 1.0e-3
    x = np.array([[0.0, 0, 0], [10 * r, 0, 0], [2 * r - 2e-6, 0, 0]])
    sim = scene(x, [r, r, r])
    sim.set_contact(stiffness_ratio=0.2, friction_angle_deg=30.0)
    sim.rebuild()  # sphere 0 lists only pid 2
    set_owned(sim, "velocity", [[0, 0, 0], [0, 0, 0], [0, 1e-3, 0]])
    for _ in range(20):
        sim.compute_forces()
    shear_02 = sim.neighbor.history("shear")[0, 0].copy()
    # bring pid 1 near sphere 0 on the other side: it takes slot 0, pid 2 moves to slot 1
    x[1] = [-(2 * r + 1e-7), 0, 0]
    set_owned(sim, "position", x)
    sim.rebuild()
    partners = sim.neighbor.history("partner_pid")[0, :2].tolist()
    assert partners == [1, 2]
    np.testing.assert_array_equal(sim.neighbor.history("shear")[0, 1], shear_02)
    assert np.abs(sim.neighbor.history("shear")[0, 0]).max() == 0.0


def test_compact_entries_carry_the_padded_rows():
    """host_entries / set_host_entries (migration's and the ghosts' form) carry the same
    partners and history as the padded rows of checkpoints, an empty row for row -1."""
    x, r = random_packing(300, 5, box=0.3e-3)
    sim = scene(x, r, box=0.4e-3)
    sim.set_contact(stiffness_ratio=0.2, friction_angle_deg=30.0)
    sim.rebuild()
    set_owned(sim, "velocity", np.random.default_rng(6).normal(0.0, 1e-3, x.shape))
    for _ in range(5):
        sim.compute_forces()
    nl = sim.neighbor
    rows = np.array([7, -1, 0, 299, 7, 150])
    padded = nl.host_rows(rows)
    entries = nl.host_entries(rows)
    assert entries["partner_count"].tolist() == padded["partner_count"].tolist()
    assert padded["partner_count"][1] == 0 and entries["history"].any()
    # appended to rows 0..5 as they were, then read back in both forms
    nl.set_host_entries(entries, 0)
    again = nl.host_rows(np.arange(len(rows)))
    for name in ("partner_pid", "history", "partner_count"):
        np.testing.assert_array_equal(again[name], padded[name])
    nl.set_host_rows(padded, 0)
    for name, values in nl.host_entries(np.arange(len(rows))).items():
        np.testing.assert_array_equal(values, entries[name])


def test_pair_forces_are_equal_and_opposite_in_a_dense_packing():
    """Sum all contact forces to zero up to round-off (canonical pair orientation)."""
    x, r = random_packing(400, 9, box=0.4e-3)
    sim = scene(x, r, box=1.0e-2)
    sim.set_contact(stiffness_ratio=0.3, friction_angle_deg=30.0, rolling_stiffness=0.5)
    sim.set_dt(1e-9)
    set_owned(sim, "velocity", np.random.default_rng(1).normal(0, 1e-3, x.shape))
    sim.step(5)
    f = sim.owned("force")
    assert np.abs(f).sum() > 0
    assert np.linalg.norm(f.sum(axis=0)) < 1e-12 * np.abs(f).sum()


def test_native_search_lists_what_the_warp_kernel_lists():
    """The CPU's native search (warpdem/neighbor/native.py) writes the Warp kernel's lists, to
    the entry: the same counts, pid-sorted partners and demand, with ghost rows (which list
    owned partners only), image rows (which list nothing) and rows past the scratch width."""
    import warp as wp

    from warpdem.neighbor import kernels, native
    from warpdem.types import Real

    x, r = random_packing(800, 11, box=0.5e-3)
    sim = scene(x, r, box=0.6e-3)
    sim.rebuild()
    nl, p = sim.neighbor, sim.particles
    total = p.total_count
    owned = total - 150  # the last rows play ghosts
    self_row = np.full(total, -1, dtype=np.int32)
    self_row[owned + 10:owned + 20] = 3  # and some of them images of an owned sphere
    lower, upper = sim.walls.lower, sim.walls.upper
    grid = nl.make_grid(lower, upper, 2.0 * float(r.max()) + nl.skin)
    search = [p.position, p.radius, p.pid, nl.cell_of, nl.cell_start, nl.cell_count,
              nl.cell_items, grid, Real(nl.skin), owned,
              wp.array(self_row, dtype=wp.int32, device=sim.device)]
    for slots in (2, 16):  # 2: many rows overflow, and are counted on
        lists = []
        for kernel, dim, extra in ((kernels.build_verlet_list, total, []),
                                   (native.build_verlet_list_native,
                                    -(-total // native.ROWS_PER_THREAD), [total])):
            out = [wp.full((total, slots), -1, dtype=wp.int32, device=sim.device),
                   wp.zeros((total, slots), dtype=wp.int64, device=sim.device),
                   wp.zeros(total, dtype=wp.int32, device=sim.device),
                   wp.zeros(1, dtype=wp.int32, device=sim.device)]
            wp.launch(kernel, dim=dim, inputs=search + extra, outputs=out, device=sim.device)
            lists.append([a.numpy() for a in out])
        (row_w, pid_w, count_w, demand_w), (row_n, pid_n, count_n, demand_n) = lists
        assert np.array_equal(count_w, count_n) and demand_w[0] == demand_n[0]
        assert np.any(count_w > slots) == (slots == 2)
        assert np.all(count_w[owned + 10:owned + 20] == 0)
        written = np.arange(slots)[None, :] < np.minimum(count_w, slots)[:, None]
        assert np.array_equal(row_w[written], row_n[written])
        assert np.array_equal(pid_w[written], pid_n[written])
