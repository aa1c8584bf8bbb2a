"""The plane viewer of 2-D skills (fast tier, no browser): a LASA shape's demonstrations, the
learnt field and the planner's reproductions, a marker per motion that the slider moves, and
an offline recording."""
import numpy as np
import pytest
import torch

import torchmanifold as tm

pytest.importorskip("viser", reason="the viz extra is not installed (pip install -e \".[viz]\")")


@pytest.fixture(scope="module")
def lasa():
    skill = tm.load_skill("lasa:Angle")
    data = skill.dataset(per_demo=30)
    model = tm.fit_manifold(data, d=1, num_kernels=10, seed=0, radius=1e-6 * skill.extent)
    gen = tm.DemonstrationPlanner(model, data).from_start(skill.starts[:3] + 1.0, skill.goal)
    return skill, data, model, gen


def test_demonstrations_field_and_reproductions(lasa, tmp_path):
    from torchmanifold.viz import PlaneViewer

    skill, data, model, gen = lasa
    with PlaneViewer() as v:
        v.show_demonstrations(data).show_field(model, data, cells=6).show_reproductions(gen)
        nodes = set(v.nodes)
        demos = int(torch.unique(data.traj).numel())
        assert {f"/demonstrations/{k}" for k in range(demos)} <= nodes
        assert {"/field", "/markers", "/reproductions/0", "/reproductions/2"} <= nodes
        field = np.asarray(v.server.scene.get_handle_by_name("/field").points)
        assert field.shape == (36, 2, 3)                       # a segment per grid point
        lengths = np.linalg.norm(field[:, 1] - field[:, 0], axis=-1)
        np.testing.assert_allclose(lengths, lengths[0], rtol=1e-5)   # unit directions, scaled
        length = gen.trajectory.shape[1]
        assert (v.frame_slider.min, v.frame_slider.max) == (0, length - 1)
        v.set_frame(7)
        markers = np.asarray(v.server.scene.get_handle_by_name("/markers").points)
        np.testing.assert_allclose(markers[:, :2], gen.trajectory[:, 7].numpy(), atol=1e-4)
        assert np.all(markers[:, 2] == 0)
        page = v.record(tmp_path / "lasa.html")
        assert b"__VISER_EMBED_DATA__" in page.read_bytes()
        with pytest.raises(ValueError, match="frame"):
            v.set_frame(length)
        with pytest.raises(ValueError, match="path"):
            v.record(tmp_path / "lasa.png")
        with pytest.raises(ValueError, match="data"):
            v.show_demonstrations(torch.zeros(5, 3))
