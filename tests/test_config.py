"""PotentialFieldConfig (agents.config): validation names the field."""

import pytest

from agents.config import PotentialFieldConfig


def test_config_validation_names_the_field():
    with pytest.raises(ValueError, match="bandwidth"):
        PotentialFieldConfig(bandwidth=0.0)
    with pytest.raises(ValueError, match="attraction_gain"):
        PotentialFieldConfig(attraction_gain=-1.0)
    with pytest.raises(ValueError, match="rho_min"):
        PotentialFieldConfig(rho_0=0.1, rho_min=0.2)
    with pytest.raises(ValueError, match="flow_gain"):
        PotentialFieldConfig(flow_gain="fast")
    with pytest.raises(ValueError, match="feedforward_gain must be a finite number >= 0; got True"):
        PotentialFieldConfig(feedforward_gain=True)
    with pytest.raises(ValueError, match="gain_att"):
        PotentialFieldConfig.from_dict({"gain_att": 1.0})
    assert PotentialFieldConfig.from_dict({"rho_0": 0.5}).rho_0 == 0.5
