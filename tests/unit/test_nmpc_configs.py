"""The NMPC controllers' configurations: the paper's kept as the paper has it, the default's
declared by its node, and an unknown controller refused by name."""
import pytest

from nmpc_node import nmpc_node
from nmpc_node.config import DEFAULT, PAPER, ConfigError, config_of


def test_the_paper_configuration_is_the_papers():
    # horizon 5, one move; weights torque 1, NOx 0.2, fuel 0.2, moves 0.1 (its Eq. of the cost)
    assert (PAPER.horizon, PAPER.control_horizon) == (5, 1)
    assert (PAPER.w_torque, PAPER.w_nox, PAPER.w_fq, PAPER.w_du) == (1.0, 0.2, 0.2, 0.1)
    assert config_of("nmpc") == PAPER


def test_the_default_is_the_speed_aware_controllers_and_its_preview_covers_the_horizon():
    from nmpc_node.spec import NMPC_SPEED
    assert config_of("nmpc_speed") == DEFAULT
    assert DEFAULT.control_horizon == 2
    assert NMPC_SPEED.preview + 1 >= DEFAULT.horizon


@pytest.mark.parametrize("node,cfg", [(nmpc_node.NmpcNode, PAPER),
                                      (nmpc_node.SpeedAwareNmpcNode, DEFAULT)])
def test_each_node_declares_its_controllers_configuration(node, cfg):
    declared = {p.name: p.default for p in node.PARAMS}
    for name, value in cfg.to_dict().items():
        assert declared[name] == value, name


def test_an_unknown_controller_has_no_configuration():
    with pytest.raises(ConfigError, match="no NMPC configuration for controller 'lpv'"):
        config_of("lpv")
