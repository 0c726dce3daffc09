"""The benchmark suite's episodes as Ray tasks (issue 11): the same rows as the serial run.

Slow (it starts a local Ray of 2 CPUs); ``.ci/run`` runs it after installing the distributed
extra, and it skips without the extra.
"""

import pytest

from agents.benchmark import SUITE, BenchmarkSuite, run_suite

NEEDS_RAY = "needs the distributed extra (ray[rllib]): pip install 'snmm-swarm[distributed]'"

# Forest-II and a held-out random layout, both episode seeds.
TWO_LAYOUTS = BenchmarkSuite(
    name="two-layouts",
    layouts=(SUITE.layouts[1], SUITE.layouts[7]),
    episode_seeds=SUITE.episode_seeds,
)


@pytest.fixture(scope="module")
def local_ray():
    ray = pytest.importorskip("ray", reason=NEEDS_RAY)
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


@pytest.mark.slow
@pytest.mark.parametrize(
    ("policy", "n_agents", "max_steps"), [("random", 12, 40), ("baseline", 12, 25)]
)
def test_ray_tasks_give_the_serial_rows_episode_for_episode(
    local_ray, capsys, policy, n_agents, max_steps
):
    kwargs = {"n_agents": n_agents, "suite": TWO_LAYOUTS, "max_steps": max_steps}
    serial = run_suite(policy, workers=1, progress=False, **kwargs)
    on_ray = run_suite(policy, ray=True, progress=True, **kwargs)
    assert [(r["layout"], r["seed"]) for r in on_ray] == TWO_LAYOUTS.episodes()
    assert on_ray == serial  # every field of every episode, bit for bit
    assert len({r["forest"] for r in serial}) == 2
    assert serial[0]["final_distance"] != serial[1]["final_distance"]  # the seeds differ
    assert "4/4" in capsys.readouterr().err  # the bar advanced as the tasks finished
    assert local_ray.is_initialized()  # a Ray the caller started is left running


def test_an_address_without_ray_is_refused():
    with pytest.raises(ValueError, match="address is only used with ray=True"):
        run_suite("random", suite=TWO_LAYOUTS, address="127.0.0.1:6379", progress=False)


def test_an_unreachable_cluster_is_one_error_in_seconds_not_minutes_of_retries():
    import socket

    from agents.ray_session import check_reachable

    with socket.socket() as server:  # a port that answers
        server.bind(("127.0.0.1", 0))
        server.listen()
        port = server.getsockname()[1]
        check_reachable(f"127.0.0.1:{port}", timeout=2)
        check_reachable(f"ray://127.0.0.1:{port}", timeout=2)
    with pytest.raises(ValueError, match=rf"no Ray cluster answers at '127.0.0.1:{port}'"):
        check_reachable(f"127.0.0.1:{port}", timeout=2)  # closed now
    check_reachable("auto")  # no port: left to Ray
