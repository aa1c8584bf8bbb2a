import pytest
import torch

import torchmanifold as tm
from torchmanifold.manifold.dimension import elbow

from .test_fit import sphere_cap


def test_elbow_rule():
    assert elbow([0.5, 1e-4]) == 1                 # a surface in R^3
    assert elbow([1e-3, 1e-8]) == 0                # a curve
    assert elbow([0.7, 0.4, 0.01, 0.005, 0.002, 0.001]) == 2
    assert elbow([0.9, 0.5]) == 1                  # nothing flattens: D − 1


def test_sphere_cap_is_two_dimensional():
    x, _ = sphere_cap(250)
    model = tm.fit_manifold(x, d="auto", num_kernels=10)
    assert model.d == 2
    table = model.meta["dimension"]
    assert table["dims"] == [1, 2] and table["heldout_error"][1] < table["heldout_error"][0]


def test_helix_is_a_curve():
    s = torch.linspace(0, 3, 200, dtype=torch.float64)[:, None]
    x = torch.cat([torch.cos(s), torch.sin(s), 0.3 * s], dim=1)
    assert tm.fit_manifold(x, d="auto", num_kernels=10).d == 1


def test_arm3_min_norm_is_two_dimensional(arm3_data):
    _, _, data = arm3_data
    assert tm.fit_manifold(data, d="auto", num_kernels=10).d == 2


def test_settled_elbow_needs_the_next_dimension():
    from torchmanifold.manifold.dimension import settled_elbow

    assert settled_elbow([0.5]) is None                    # e(2) unknown: not settled
    assert settled_elbow([0.5, 0.3]) is None
    assert settled_elbow([0.5, 0.3, 0.295]) == 1
    errors = [0.7, 0.4, 0.01, 0.005, 0.002, 0.001]
    assert settled_elbow(errors[:4]) == elbow(errors) == 2


def test_stopping_at_the_elbow_changes_nothing_it_fitted():
    """Same fits as the full cross-validation for the dimensions it tries (to the last bit), the
    same choice, and no fit beyond d + 1."""
    from torchmanifold.manifold.dimension import select_dimension
    from torchmanifold.manifold.fit import prepare_graph

    g = torch.Generator().manual_seed(0)
    y = torch.rand(200, 2, generator=g, dtype=torch.float64)
    a = torch.randn(2, 5, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    x = torch.sin(1.2 * y @ a)                             # a curved 2-manifold in R^5
    states, graph = prepare_graph(x)
    kwargs = dict(num_kernels=8, restarts=1, max_iter=5, init="pca")
    full = select_dimension(states, graph, **kwargs)
    early = select_dimension(states, graph, stop_at_elbow=True, **kwargs)
    assert full.dims == [1, 2, 3, 4] and full.d == 2
    assert early.dims == [1, 2, 3] and early.d == 2
    assert early.errors == full.errors[:3] and early.train_errors == full.train_errors[:3]


def test_auto_fits_the_chosen_d_as_a_direct_fit_would():
    x, _ = sphere_cap(200)
    auto = tm.fit_manifold(x, d="auto", num_kernels=8)
    direct = tm.fit_manifold(x, d=auto.d, num_kernels=8)
    assert auto.d == 2
    torch.testing.assert_close(auto.theta, direct.theta, rtol=0, atol=0)
    assert auto.meta["fit"]["objective"] == direct.meta["fit"]["objective"]
    assert auto.meta["settings"] == direct.meta["settings"]


@pytest.mark.parametrize("skill, n, kernels, expected", [("arm3_weighted", 100, 10, 2),
                                                          ("kuka_tray", 100, 20, 3)])
def test_auto_dimension_of_the_paper_skills(skill, n, kernels, expected):
    """d="auto" (the quick cross-validation) chooses what the full one chose: measured
    arm3_weighted e(d) = 0.26, 6.7e-4 (full: 0.12, 2e-4); kuka_tray 0.30, 0.10, 1.8e-4,
    1.7e-4 (full: 0.21, 0.094, 1e-4, 1e-4, 0, 0)."""
    data = tm.load_skill(skill).dataset(n, seed=0, progress=False)
    model = tm.fit_manifold(data, d="auto", num_kernels=kernels, seed=0)
    table = model.meta["dimension"]
    assert model.d == expected == table["d"]
    assert table["dims"] == list(range(1, expected + 2 if expected + 1 < data.q.shape[1]
                                       else expected + 1))
    e = table["heldout_error"]
    # clear-cut: one more dimension below d explains > 5 %, above it < 0.5 %
    assert e[expected - 2] - e[expected - 1] > 0.05
    assert (e[expected - 1] - e[expected] if expected < len(e) else e[expected - 1]) < 5e-3


@pytest.mark.integration
@pytest.mark.parametrize("skill, n, kernels", [("arm3_weighted", 300, 10), ("kuka_tray", 300, 20)])
def test_auto_dimension_agrees_with_the_full_cross_validation(skill, n, kernels):
    from torchmanifold.manifold.dimension import select_dimension
    from torchmanifold.manifold.fit import init_features, prepare_graph

    data = tm.load_skill(skill).dataset(n, seed=0, progress=False)
    states, graph = prepare_graph(data)
    full = select_dimension(states, graph, num_kernels=kernels, restarts=3, max_iter=300,
                            features=init_features(states, kernels, 0))
    assert tm.fit_manifold(data, d="auto", num_kernels=kernels, seed=0).d == full.d


def test_gaps_near_the_threshold_are_refined():
    from torchmanifold.manifold.dimension import _ambiguous

    # NAO's weight-shift phase after two iterations per fold: e(3) − e(4) = 0.007 is too close
    # to the 1 % threshold to trust; after refinement (4 iterations) 0.0022 is not
    assert _ambiguous([0.4, 0.098, 0.021, 0.014], index=2, tol=0.01) == [2]
    assert _ambiguous([0.4, 0.098, 0.0034, 0.0012], index=2, tol=0.01) == []
    assert _ambiguous([0.3, 0.1, 0.00018, 0.00017], index=2, tol=0.01) == []


@pytest.mark.integration
def test_auto_dimension_of_the_nao_walking_phases():
    """The experiment's data (25 steps, 250 poses per phase, K = 20): the full cross-validation
    chose 3 for both phases of both legs (nao_walk's cv_d); so does d="auto", fitting the
    dimensions up to one past the elbow (the shift phase's e(4) − e(5) refines it once more)."""
    from torchmanifold.experiments.nao_walk import LEGS
    from torchmanifold.skills.nao import NaoWalk

    _, swing, shift = NaoWalk(LEGS["left"]).steps(25, seed=0)
    for data in (swing, shift):
        model = tm.fit_manifold(data, d="auto", num_kernels=20, seed=0)
        dims = model.meta["dimension"]["dims"]
        assert model.d == 3 and dims[:4] == [1, 2, 3, 4] and len(dims) <= 5


@pytest.mark.integration
@pytest.mark.parametrize("kernels", [10, 20, 40])
def test_auto_dimension_of_nao_balance(kernels):
    """Table II's data (500 poses): the full cross-validation chooses d = 3 for K = 10, 20 and
    40 (measured e(d) at K = 40: 0.19, 0.064, 0.0017, 2.7e-4, ...); so does d="auto"."""
    data = tm.load_skill("nao_balance").dataset(500, seed=0, progress=False)
    assert tm.fit_manifold(data, d="auto", num_kernels=kernels, seed=0).d == 3


def test_select_dimension_checks_its_states_and_graph():
    states = torch.randn(30, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    graph = tm.neighbourhood_graph(states)
    with pytest.raises(ValueError, match="states: expected finite values"):
        tm.select_dimension(states.clone().index_fill_(0, torch.tensor([3]), float("nan")),
                            graph, num_kernels=4)
    with pytest.raises(ValueError, match="states: expected a float32 or float64 tensor"):
        tm.select_dimension(states.int(), graph, num_kernels=4)
    with pytest.raises(ValueError, match="graph: expected a graph over the 29 states"):
        tm.select_dimension(states[:29], graph, num_kernels=4)


def test_the_table_says_what_was_computed():
    """The quick choice's table: e(d) of the dimensions fitted, their ALS iterations, the folds
    and the candidates left unfitted; as_dict/from_dict round-trip it, and a table stored
    before those were recorded still reads."""
    from torchmanifold.manifold.dimension import DimensionChoice

    x, _ = sphere_cap(200)
    x = torch.cat([x, 0.01 * x[:, :1] ** 2, 0.02 * x[:, 1:2] ** 2], 1)   # D = 5, a 2-D cap
    model = tm.fit_manifold(x, d="auto", num_kernels=8)
    choice = DimensionChoice.from_dict(model.meta["dimension"])
    assert choice.d == model.d == 2
    assert choice.dims == [1, 2, 3] and choice.candidates == [1, 2, 3, 4]
    assert choice.folds == 3 and len(choice.iterations) == 3
    assert all(2 <= i <= 30 for i in choice.iterations)   # AUTO: first_iter 2, max_iter 30
    assert DimensionChoice.from_dict(choice.as_dict()) == choice
    text = choice.table()
    assert "<- chosen" in text.splitlines()[2] and "3-fold" in text
    assert "d = 4 not fitted" in text
    old = {k: v for k, v in choice.as_dict().items()
           if k in ("d", "dims", "heldout_error", "train_error")}
    assert "not fitted" not in DimensionChoice.from_dict(old).table()


def test_nothing_to_choose_takes_the_only_candidate_without_cross_validation():
    """D = 2 (a LASA shape): d = 1 is the only proper dimension, taken without a fit, and the
    table says so; a direct fit and d="auto" then give the same model. Improper candidates are
    refused."""
    skill = tm.load_skill("lasa:Angle")
    data = skill.dataset(per_demo=30)
    from torchmanifold.manifold.problem import prepare_graph
    states, graph = prepare_graph(data, radius=0.1 * skill.extent)
    choice = tm.select_dimension(states, graph, num_kernels=8)
    assert choice.d == 1 and choice.dims == [] and choice.candidates == [1]
    assert "the only candidate dimension" in choice.table()
    auto = tm.fit_manifold(data, d="auto", num_kernels=8, seed=0)
    direct = tm.fit_manifold(data, d=1, num_kernels=8, seed=0)
    assert auto.d == 1 and torch.equal(auto.theta, direct.theta)
    with pytest.raises(ValueError, match="dims"):
        tm.select_dimension(states, graph, num_kernels=8, dims=[0, 1])
    with pytest.raises(ValueError, match="dims"):
        tm.select_dimension(states, graph, num_kernels=8, dims=[2])
