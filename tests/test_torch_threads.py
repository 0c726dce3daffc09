"""The torch threads rule (agents.torch_threads): the numbers it picks and what it sets."""

import pytest

from agents.torch_threads import available_cores, set_torch_threads, torch_threads


@pytest.mark.parametrize(
    "requested, workers, cores, expected",
    [
        (None, 1, 2, 2),  # alone: every core (torch's default)
        (None, 2, 2, 1),  # two benchmark workers on two cores: one thread each
        (None, 3, 2, 1),  # more workers than cores: still one
        (None, 2, 8, 4),
        (None, 3, 8, 2),
        (3, 2, 2, 3),  # an explicit number wins
        (1, 1, 8, 1),
    ],
)
def test_the_rule(requested, workers, cores, expected):
    assert torch_threads(requested, workers=workers, cores=cores) == expected


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"requested": 0, "workers": 1}, "torch_threads"),
        ({"requested": 2.0, "workers": 1}, "torch_threads"),
        ({"requested": True, "workers": 1}, "torch_threads"),
        ({"requested": None, "workers": 0}, "workers"),
        ({"requested": None, "workers": 1, "cores": 0}, "cores"),
    ],
)
def test_bad_values_name_the_field(kwargs, field):
    requested = kwargs.pop("requested")
    with pytest.raises(ValueError, match=field):
        torch_threads(requested, **kwargs)


def test_set_torch_threads_sets_and_returns_the_number():
    torch = pytest.importorskip("torch")
    before = torch.get_num_threads()
    try:
        assert set_torch_threads(1, workers=2) == 1 == torch.get_num_threads()
        expected = max(1, available_cores() // 2)
        assert set_torch_threads(workers=2) == expected == torch.get_num_threads()
        with pytest.raises(ValueError, match="torch_threads"):
            set_torch_threads(-1)
        assert torch.get_num_threads() == expected  # a refused number changes nothing
    finally:
        torch.set_num_threads(before)
