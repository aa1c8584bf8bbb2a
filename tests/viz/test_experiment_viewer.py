"""The experiments' viewer switch (``--viewer DIR``): the obstacle study's recording per skill of
its constrained geodesics around the spheres, Table I's per robot of the pushed rollouts
(integration tier: the quick runs on one skill or robot)."""
import pytest

pytest.importorskip("viser", reason="the viz extra is not installed (pip install -e \".[viz]\")")


@pytest.mark.integration
def test_obstacle_study_records_each_skill(tmp_path):
    from torchmanifold.experiments import obstacles as study

    study.main(quick=True, skills=["arm3_weighted"], out=tmp_path / "out",
               viewer=tmp_path / "viewer")
    page = tmp_path / "viewer" / "obstacles_arm3_weighted.html"
    data = page.read_bytes()
    assert b"__VISER_EMBED_DATA__" in data and len(data) > 100_000


@pytest.mark.integration
def test_controller_experiment_records_the_pushed_rollouts(tmp_path):
    from torchmanifold.experiments import table1

    table1.main(quick=True, robots=["arm3"], out=tmp_path / "out", figures=False,
                viewer=tmp_path / "viewer")
    data = (tmp_path / "viewer" / "table1_arm3.html").read_bytes()
    assert b"__VISER_EMBED_DATA__" in data and len(data) > 100_000
