"""The model's variants (``RfeModel.rigid``, ``RfeModel.with_payload``) are the models rebuilt from
the changed description, array for array, built once per model and safe to share between
threads."""

from __future__ import annotations

import pickle
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from flexarm_ros.description.motion import paper_motion
from flexarm_ros.description.spec import Payload, paper_config
from flexarm_ros.model import build_model, simulate


def _same_model(a, b) -> None:
    """Every array of the kernel chain and the coordinates equal bit for bit, and the names."""
    assert a.q_names == b.q_names and a.drive_names == b.drive_names
    for x, y in zip(a.kernel, b.kernel):
        assert x.dtype == y.dtype and x.tobytes() == y.tobytes()
    for x, y in zip(a.coordinates, b.coordinates):
        assert x.tobytes() == y.tobytes()
    assert (a.p_body, a.p_offset.tobytes()) == (b.p_body, b.p_offset.tobytes())
    assert a.gravity.tobytes() == b.gravity.tobytes()


def test_rigid_variant_is_the_model_rebuilt_with_n_0_and_built_once():
    cfg = paper_config().with_flexible(n=3)
    model = build_model(cfg)
    rigid = model.rigid
    assert rigid is model.rigid
    assert rigid.n == 0 and rigid.flex_index.size == 0
    _same_model(rigid, build_model(cfg.with_flexible(n=0)))


def test_every_flexible_link_of_the_rigid_variant_is_rigid():
    """A link with its own n (the second beam of the two-link arm: n = 4) is rigid too."""
    from flexarm_ros.description.paths import default_config_dir
    from flexarm_ros.description.spec import load_manipulator

    cfg = load_manipulator(default_config_dir() / "robots" / "two_flexible_links" / "flexible.yaml")
    model = build_model(cfg)
    assert {f.n for f in model.flexible_links} == {5, 4}
    assert [f.n for f in model.rigid.flexible_links] == [0, 0]
    assert model.rigid.flex_index.size == 0


def test_payload_variant_is_the_model_rebuilt_with_it_and_built_once_per_payload():
    cfg = paper_config().with_flexible(n=2)
    model = build_model(cfg)
    heavy = Payload(frame="P", mass=2.0)
    assert model.with_payload(None) is model
    loaded = model.with_payload(heavy)
    assert loaded is model.with_payload(Payload(frame="P", mass=2.0))  # equal payload: same
    assert loaded is not model.with_payload(Payload(frame="P", mass=3.0))
    _same_model(loaded, build_model(cfg.with_payload(heavy)))
    assert loaded.total_mass == model.total_mass + 2.0
    assert loaded.with_payload(heavy) is loaded  # its own payload
    _same_model(loaded.rigid, build_model(cfg.with_payload(heavy).with_flexible(n=0)))


def test_a_variant_shared_by_threads_simulates_as_in_one():
    """Threads asking for the same variant at once get one model, and their simulations on it
    equal a simulation alone (the model holds no workspace)."""
    model = build_model(paper_config().with_flexible(n=2).with_integrator(step=0.01))
    payload = Payload(frame="P", mass=1.0)
    motion = paper_motion()
    alone = simulate(build_model(model.config.with_payload(payload)), motion)
    with ThreadPoolExecutor(4) as pool:
        variants = list(pool.map(lambda _: model.with_payload(payload), range(8)))
        sims = list(pool.map(lambda m: simulate(m, motion), variants))
    assert all(v is variants[0] for v in variants)
    for sim in sims:
        np.testing.assert_array_equal(sim.phi, alone.phi)
        np.testing.assert_array_equal(sim.moments, alone.moments)


def test_a_model_with_its_variants_pickles():
    """Ray ships models by pickle: the variant cache goes along, without a lock in it."""
    model = build_model(paper_config().with_flexible(n=1))
    rigid = model.rigid
    copy = pickle.loads(pickle.dumps(model))
    _same_model(copy, model)
    _same_model(copy.rigid, rigid)
