"""`filter.temporal`: kernel vs its numpy float64 twin on random and real inputs, and the
behaviours a user relies on: pass-through without history, the 1/(n+1) running mean up to
the cap, rejection at disocclusions (depth and normal), the neighbourhood clamp, and a
graph that accumulates over frames (`gtao_temporal`)."""
from __future__ import annotations

import numpy as np
import pytest

import clao
from clao.reference.temporal import temporal_output, temporal_reference
from clao.stages.temporal import temporal

from seeds import get_seed, seed_note

TOL = 1e-5          # float32 kernel vs float64 twin: a blend of values in [0, 1]


def _history(g, rng, jitter=0.01):
    h, w = g["depth"].shape
    return {"ao": rng.uniform(0, 1, (h, w)).astype(np.float32),
            "length": rng.integers(0, 40, (h, w)).astype(np.float32),
            "depth": (g["depth"] * rng.uniform(1 - jitter, 1 + jitter, (h, w))).astype(np.float32),
            "normal": g["normal"]}


class TestTwin:
    @pytest.mark.parametrize("clamp_radius", [0, 1, 2])
    def test_random_inputs(self, device, gbuffer_small, clamp_radius):
        seed = get_seed() + clamp_radius
        rng = np.random.default_rng(seed)
        g, view = gbuffer_small
        h, w = g["depth"].shape
        src = rng.uniform(0, 1, (h, w)).astype(np.float32)
        motion = rng.uniform(-3, 3, (h, w, 2)).astype(np.float32)
        hist = _history(g, rng, 0.03)
        a = rng.uniform(-0.05, 0.05, 3)
        vm0 = np.eye(4)
        vm1 = np.eye(4)
        vm1[:3, 3] = a
        out, length = temporal(src, g["position"], g["normal"], g["depth"], motion,
                               history=hist, view_matrix=vm1, previous_view_matrix=vm0,
                               device=device, clamp_radius=clamp_radius, max_frames=16)
        from clao.reference.motion import previous_from_current
        ro, rl = temporal_reference(src, g["position"], g["normal"], g["depth"], motion, hist,
                                    previous_from_current(vm1, vm0), clamp_radius=clamp_radius,
                                    max_frames=16)
        ro = temporal_output(ro, g["depth"])
        # a tap whose depth sits within float32 rounding of the tolerance may be decided
        # either way: allow a handful of such pixels
        bad = (np.abs(out - ro) > TOL) | (np.abs(length - rl) > 1e-3)
        assert bad.sum() <= 2, f"{bad.sum()} pixels differ {seed_note(seed)}"
        assert 0.05 < ((rl > 1) & (g["mask"] > 0)).mean() < 0.95   # both paths exercised

    def test_real_gbuffer(self, device, shared_scenes):
        """The bunny's G-buffer from two frames of an orbit, the second frame accumulated."""
        from clao.scene import scene_from_dict
        scene = scene_from_dict({
            "camera_path": {"orbit": {"center": [0, 0.1, 0], "radius": 0.35, "height": 0.1,
                                      "turns": 0.05}, "fov_y": 40},
            "image": {"width": 64, "height": 48},
            "objects": [{"mesh": str(shared_scenes / "stanford-bunny.obj")},
                        {"primitive": "plane", "size": [1, 1]}]})
        graph = "gtao_temporal"
        r = clao.render(scene, graph, device=device, frames=2,
                        outputs=["ao_raw", "gbuffer.position", "gbuffer.normal",
                                 "gbuffer.depth", "gbuffer.motion", "history_length"])
        f0, f1 = (f.outputs for f in r.frames)
        hist = {"ao": f0["ao_raw"], "length": f0["history_length"],
                "depth": f0["gbuffer.depth"], "normal": f0["gbuffer.normal"]}
        from clao.reference.motion import previous_from_current
        m = previous_from_current(r.frames[1].camera.view_matrix,
                                  r.frames[0].camera.view_matrix)
        ro, rl = temporal_reference(f1["ao_raw"], f1["gbuffer.position"], f1["gbuffer.normal"],
                                    f1["gbuffer.depth"], f1["gbuffer.motion"], hist, m)
        ro = temporal_output(ro, f1["gbuffer.depth"])      # raw GTAO here exceeds 1 (unclamped)
        out, length = temporal(f1["ao_raw"], f1["gbuffer.position"], f1["gbuffer.normal"],
                               f1["gbuffer.depth"], f1["gbuffer.motion"], history=hist,
                               view_matrix=r.frames[1].camera.view_matrix,
                               previous_view_matrix=r.frames[0].camera.view_matrix,
                               device=device)
        bad = (np.abs(out - ro) > TOL) | (np.abs(length - rl) > 1e-3)
        assert bad.mean() < 0.002, bad.sum()
        np.testing.assert_allclose(f1["history_length"], length, atol=1e-6)
        assert (rl == 2).mean() > 0.3          # most of the bunny and floor keep history


class TestBehaviour:
    def test_no_history_is_a_pass_through(self, device, gbuffer_small):
        g, _ = gbuffer_small
        rng = np.random.default_rng(get_seed())
        src = rng.uniform(0, 1, g["depth"].shape).astype(np.float32)
        out, n = temporal(src, g["position"], g["normal"], g["depth"],
                          np.zeros(g["depth"].shape + (2,), np.float32), device=device)
        assert np.array_equal(out, src)
        assert np.array_equal(n, g["mask"])

    def test_running_mean_then_exponential(self, device, gbuffer_small):
        """A still camera, clamp off: frame k's output is the mean of the frames so far
        while k < max_frames, then an exponential average of weight 1/max_frames."""
        g, _ = gbuffer_small
        rng = np.random.default_rng(get_seed())
        shape = g["depth"].shape
        still = np.zeros(shape + (2,), np.float32)
        frames = [rng.uniform(0, 1, shape).astype(np.float32) for _ in range(7)]
        hist, cap = None, 4
        fg = g["mask"] > 0
        ema = None
        for k, src in enumerate(frames):
            out, n = temporal(src, g["position"], g["normal"], g["depth"], still,
                              history=hist, device=device, clamp_radius=0, max_frames=cap)
            if k < cap:
                want = np.mean(frames[:k + 1], axis=0)
                ema = want.astype(np.float64)
            else:
                ema = ema + (src - ema) / cap
                want = ema
            np.testing.assert_allclose(out[fg], want[fg], atol=2e-6)
            assert np.all(n[fg] == min(k + 1, cap))
            hist = {"ao": out, "length": n, "depth": g["depth"], "normal": g["normal"]}

    def test_disocclusion_by_depth_and_normal_drops_history(self, device, gbuffer_small):
        g, _ = gbuffer_small
        shape = g["depth"].shape
        still = np.zeros(shape + (2,), np.float32)
        src = np.full(shape, 0.25, np.float32)
        fg = g["mask"] > 0
        base = {"ao": np.full(shape, 0.75, np.float32), "length": np.full(shape, 9, np.float32),
                "depth": g["depth"], "normal": g["normal"]}
        out, n = temporal(src, g["position"], g["normal"], g["depth"], still, history=base,
                          device=device, clamp_radius=0)
        assert np.all(n[fg] == 10)                                   # kept
        np.testing.assert_allclose(out[fg], 0.75 + (0.25 - 0.75) / 10, atol=1e-6)
        for changed in ({"depth": g["depth"] * 1.03},                # beyond 2 %
                        {"normal": -g["normal"]}):                   # a back face
            hist = {**base, **{k: v.astype(np.float32) for k, v in changed.items()}}
            out, n = temporal(src, g["position"], g["normal"], g["depth"], still,
                              history=hist, device=device, clamp_radius=0)
            assert np.all(n[fg] == 1) and np.all(out[fg] == 0.25), list(changed)
        hist = {**base, "depth": (g["depth"] * 1.015).astype(np.float32)}   # within 2 %
        _, n = temporal(src, g["position"], g["normal"], g["depth"], still, history=hist,
                        device=device, clamp_radius=0)
        assert np.all(n[fg] == 10)

    def test_clamp_limits_a_stale_history(self, device, gbuffer_small):
        g, _ = gbuffer_small
        shape = g["depth"].shape
        src = np.full(shape, 0.4, np.float32)
        hist = {"ao": np.full(shape, 0.9, np.float32), "length": np.full(shape, 31, np.float32),
                "depth": g["depth"], "normal": g["normal"]}
        out, _ = temporal(src, g["position"], g["normal"], g["depth"],
                          np.zeros(shape + (2,), np.float32), history=hist, device=device)
        fg = g["mask"] > 0
        assert np.allclose(out[fg], 0.4)       # clamped to the (flat) neighbourhood's range


class TestGraph:
    def test_accumulation_lowers_flicker_on_a_still_camera(self):
        """gtao_temporal on 8 still frames: per-frame noise varies the raw AO, the
        accumulated AO varies far less (its temporal std over the last frames)."""
        from clao.scene import scene_from_dict
        scene = scene_from_dict({"camera": {"position": [2.5, 2, 3], "look_at": [0, 0.4, 0]},
                                 "image": {"width": 64, "height": 48},
                                 "objects": [{"primitive": "plane", "size": [8, 8]},
                                             {"primitive": "sphere", "radius": 0.6,
                                              "transform": {"translate": [0, 0.6, 0]}},
                                             {"primitive": "box", "extents": [1, 1, 1],
                                              "transform": {"translate": [1, 0.5, -0.6]}}]})
        r = clao.render(scene, "gtao_temporal", device="cpu", frames=8,
                        overrides={"denoise.blur_beta": 1e6},      # the denoise off, nearly
                        outputs=["ao_raw", "ao", "history_length", "gbuffer.mask"])
        raw = np.stack([f.outputs["ao_raw"] for f in r.frames])
        acc = np.stack([f.outputs["ao"] for f in r.frames])
        m = r.frames[0].outputs["gbuffer.mask"] > 0
        assert np.all(r.frames[-1].outputs["history_length"][m] == 8)
        flicker_raw = raw[4:].std(0)[m].mean()
        flicker_acc = acc[4:].std(0)[m].mean()
        assert flicker_raw > 0.01 and flicker_acc < 0.25 * flicker_raw, \
            (flicker_raw, flicker_acc)


class TestUnclampedGTAO:
    """GTAO's `clamp_above: false` with `normalize: false` (what gtao_temporal uses): one
    slice's estimate may exceed 1; clamping it each frame biases an accumulation darker."""

    def test_kernel_matches_twin(self, device, gbuffer_small):
        from clao.reference.gtao import gtao_reference
        from clao.stages.gtao import GTAO, gtao
        g, view = gbuffer_small
        seed = 11
        got = gtao(g["position"], g["normal"], g["depth"], view, device=device, slices=1,
                   steps=3, falloff=False, clamp_above=False, normalize=False, seed=seed)
        dirs, jitter = GTAO.noise_tables(1, seed)
        want = gtao_reference(g["position"], g["normal"], g["depth"], view, dirs, jitter, 0.5,
                              steps=3, falloff=False, clamp_above=False, normalize=False)
        diff = np.abs(got - want)
        assert (diff > 1e-4).mean() <= 0.01 and diff.max() <= 2.0
        assert (want > 1.0 + 1e-3).any() and (got > 1.0 + 1e-3).any()
        clamped = gtao(g["position"], g["normal"], g["depth"], view, device=device, slices=1,
                       steps=3, falloff=False, normalize=False, seed=seed)
        assert clamped.max() <= 1.0
        np.testing.assert_array_equal(np.minimum(got, 1.0), clamped)

    def test_one_slice_over_frames_is_unbiased(self):
        """The mean of 16 frames of 1-slice GTAO (per-frame noise, not normalised) is within
        0.02 of 8-slice GTAO unclamped, and 0.05 darker clamped: why the temporal graph
        unclamps."""
        from clao.scene import scene_from_dict
        scene = scene_from_dict({"camera": {"position": [2.5, 2, 3], "look_at": [0, 0.4, 0]},
                                 "image": {"width": 64, "height": 48},
                                 "objects": [{"primitive": "plane", "size": [8, 8]},
                                             {"primitive": "sphere", "radius": 0.6,
                                              "transform": {"translate": [0, 0.6, 0]}}]})
        eight = clao.render(scene, "gtao", device="cpu",
                            overrides={"gtao.slices": 8, "gtao.normalize": False},
                            outputs=["ao_raw", "gbuffer.mask"]).outputs
        m = eight["gbuffer.mask"] > 0
        means = {}
        for clamp in (True, False):
            r = clao.render(scene, "gtao", device="cpu", frames=16, outputs=["ao_raw"],
                            overrides={"gtao.slices": 1, "gtao.clamp_above": clamp,
                                       "gtao.normalize": False})
            means[clamp] = np.mean([f.outputs["ao_raw"] for f in r.frames], axis=0)
        err = {k: np.abs(v - eight["ao_raw"])[m].mean() for k, v in means.items()}
        assert err[False] < 0.02 and err[True] > err[False] + 0.05, err

    def test_ssao_temporal_accumulates(self):
        """ssao_temporal on 8 still frames: SSAO at 8 samples with its noise turned frame to
        frame; the accumulated AO flickers far less than the raw and ends near the mean of
        the raw frames (the clamp to the neighbourhood's range aside). With the seed's
        nearest-pixel depth test, whose self-occlusion of the floor gives every floor pixel
        some flicker (the default depth test leaves the open floor exactly 1)."""
        from clao.scene import scene_from_dict
        scene = scene_from_dict({"camera": {"position": [2.5, 2, 3], "look_at": [0, 0.4, 0]},
                                 "image": {"width": 64, "height": 48},
                                 "objects": [{"primitive": "plane", "size": [8, 8]},
                                             {"primitive": "box", "extents": [1, 1, 1],
                                              "transform": {"translate": [0, 0.5, 0]}}]})
        r = clao.render(scene, "ssao_temporal", device="cpu", frames=8,
                        overrides={"ssao.depth_test": "nearest"},
                        outputs=["ao_raw", "ao", "gbuffer.mask"])
        raw = np.stack([f.outputs["ao_raw"] for f in r.frames])
        acc = np.stack([f.outputs["ao"] for f in r.frames])
        m = r.frames[0].outputs["gbuffer.mask"] > 0
        assert raw[4:].std(0)[m].mean() > 0.01
        assert acc[4:].std(0)[m].mean() < 0.3 * raw[4:].std(0)[m].mean()
        assert np.abs(acc[-1] - raw.mean(0))[m].mean() < 0.02
