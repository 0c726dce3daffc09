import json

from snmm_swarm.ablation import VARIANTS
from snmm_swarm.cli import main


def test_ablation_separates_the_paper_terms_from_ours(tmp_path):
    out, figure = tmp_path / "ablation.json", tmp_path / "ablation.png"
    argv = ["ablation", "--n-agents", "40", "--max-steps", "300", "--quiet"]
    assert main([*argv, "--json", str(out), "--figure", str(figure)]) == 0
    rows = {r["variant"]: r for r in json.loads(out.read_text())}
    assert list(rows) == [v[0] for v in VARIANTS]
    paper, both = rows["paper's terms only"], rows["+ both (default)"]
    # The claim in the README: the paper's terms alone leave most agents behind; with our
    # two additions the swarm succeeds.
    assert not paper["success"] and paper["in_goal"] < 0.5
    assert both["success"] and both["in_goal"] >= 0.95
    assert both["episode_steps"] < 300
    assert figure.stat().st_size > 0


def test_ablation_bad_names_exit_cleanly(capsys):
    assert main(["ablation", "--forest", "nowhere", "--quiet"]) == 2
    assert "argument --forest: unknown forest 'nowhere'" in capsys.readouterr().err
