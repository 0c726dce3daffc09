import json

from snmm_swarm.cli import main
from snmm_swarm.experiments.ablation import VARIANTS, Variant
from snmm_swarm.experiments.paper_controller_sweep import SWEPT_SETTINGS


def test_ablation_separates_the_paper_terms_from_ours(tmp_path):
    out, figure = tmp_path / "ablation.json", tmp_path / "ablation.png"
    argv = ["ablation", "--n-agents", "40", "--max-steps", "300", "--quiet"]
    assert main([*argv, "--json", str(out), "--figure", str(figure)]) == 0
    rows = {r["variant"]: r for r in json.loads(out.read_text())}
    assert list(rows) == [v.label for v in VARIANTS]
    paper, swept = rows["paper's terms only"], rows["paper's terms only, best swept settings"]
    both = rows["+ both (default)"]
    # The claims in the README: with the defaults tuned for our controller the paper's terms
    # alone leave most agents behind; with the swept bandwidth and gain they do far better;
    # with our two additions the swarm succeeds.
    assert not paper["success"] and paper["in_goal"] < 0.5
    assert swept["in_goal"] > paper["in_goal"] + 0.3
    assert swept["controller"]["bandwidth"] == SWEPT_SETTINGS["bandwidth"]
    assert swept["controller"]["attraction_gain"] == SWEPT_SETTINGS["attraction_gain"]
    assert swept["controller"]["flow_gain"] == swept["controller"]["feedforward_gain"] == 0
    assert swept["retime_speed"] == SWEPT_SETTINGS["retime_speed"]
    assert both["success"] and both["in_goal"] >= 0.95
    assert both["episode_steps"] < 300
    assert figure.stat().st_size > 0


def test_a_variant_changes_only_its_fields():
    default = Variant("default").config()
    paper = Variant("paper", flow_gain=0.0, feedforward_gain=0.0, bandwidth=3.0).config()
    assert (paper.flow_gain, paper.feedforward_gain, paper.bandwidth) == (0.0, 0.0, 3.0)
    assert paper.attraction_gain == default.attraction_gain
    assert paper.rho_0 == default.rho_0 and paper.safety_margin == default.safety_margin


def test_ablation_bad_names_exit_cleanly(capsys):
    assert main(["ablation", "--forest", "nowhere", "--quiet"]) == 2
    assert "argument --forest: unknown forest 'nowhere'" in capsys.readouterr().err
