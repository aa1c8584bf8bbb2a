"""The obstacle study's viewer switch (``--viewer DIR``): a recording per skill of its
constrained geodesics around the spheres (integration tier: the quick study on one skill)."""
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
