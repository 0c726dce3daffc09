"""Experiment A runs end to end with tiny settings and supports the paper's claim at N_C = 2."""

import json

import numpy as np
import pytest

from snmm_swarm.cli import main
from snmm_swarm.experiments import experiment_a


def test_experiment_a_writes_json_and_figure(tmp_path):
    out, fig = tmp_path / "a.json", tmp_path / "a.png"
    status = main(
        [
            "experiment-a",
            "--seed",
            "1",
            "--max-components",
            "2",
            "--json",
            str(out),
            "--figure",
            str(fig),
            "--quiet",
            "--no-em",
            "--dpi",
            "40",
        ]
    )
    assert status == 0
    assert fig.stat().st_size > 1000
    result = json.loads(out.read_text())
    assert result["n_components"] == [1, 2]
    assert set(result["nll"]) == {"gmm", "snmm_gmm", "snmm"}
    assert all(len(v) == 2 for v in result["nll"].values())
    assert set(result["fit_seconds"]) == {"gmm", "snmm"}
    assert set(result["bic_choice"]) == {"gmm", "snmm"}
    assert np.isfinite(result["truth_nll"])
    nll = result["nll"]
    # The paper's claim at N_C = 2: the SNMM describes the skewed data far better than the
    # GMM (and than the GMM's parameters in SNMM form), and about as well as the truth.
    assert nll["snmm"][1] < nll["gmm"][1] - 20
    assert nll["snmm"][1] < nll["snmm_gmm"][1]
    assert nll["snmm"][1] <= result["truth_nll"] + 1e-6


def test_ground_truth_cuts_both_components():
    occ = experiment_a.occupancy_map()
    truth = experiment_a.ground_truth(occ)
    masses = np.exp(truth.log_normalizers_)
    assert np.all((masses > 0.5) & (masses < 0.9))


@pytest.mark.slow
def test_default_solver_is_no_worse_than_algorithm_1_on_the_full_experiment():
    result = experiment_a.run_experiment(seed=0, max_components=5, algorithm_1=True, verbose=False)
    nll = result["nll"]
    for k, lbfgs, em in zip(result["n_components"], nll["snmm"], nll["snmm_em"], strict=True):
        assert lbfgs <= em + 1e-6, f"N_C={k}: L-BFGS {lbfgs:.4f} > Algorithm 1 {em:.4f}"
    # The paper's claim: 2 SNMM components describe the data better than 5 GMM components.
    assert nll["snmm"][1] < min(nll["gmm"])
