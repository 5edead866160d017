"""The plant's /clock rate (``clock_rate_hz``), in-process: /clock on the first step of each
period, every step with 0, a re-sent step repeats the last tick, time going back restarts."""

import pytest
from rclpy.parameter import Parameter

from quad_fntsmc.nodes.plant_node import PlantNode

MS = 1_000_000


@pytest.fixture
def make_plant(rclpy_context):
    made = []

    def make(clock_rate_hz):
        node = PlantNode(parameter_overrides=[Parameter('scenario', value='hover'),
                                              Parameter('clock_rate_hz', value=clock_rate_hz)])
        made.append(node)
        return node
    yield make
    for node in made:
        node.destroy_node()


def test_clock_on_the_first_step_of_each_period(make_plant):
    plant = make_plant(100.0)                       # steps every 2 ms, /clock every 10 ms
    sent = [plant.backend._clock_stamp(k * 2 * MS, resend=False) for k in range(12)]
    assert sent == [0, None, None, None, None, 10 * MS, None, None, None, None, 20 * MS, None]
    assert plant.backend._clock_stamp(22 * MS, resend=True) == 20 * MS     # a re-sent step: last tick
    assert plant.backend._clock_stamp(20 * MS, resend=True) == 20 * MS     # a re-sent tick step
    assert plant.backend._clock_stamp(4 * MS, resend=False) == 4 * MS      # time went back: restart
    assert plant.backend._clock_stamp(6 * MS, resend=False) is None
    assert plant.backend._clock_stamp(10 * MS, resend=False) == 10 * MS


def test_clock_rate_zero_is_every_step(make_plant):
    plant = make_plant(0.0)
    assert [plant.backend._clock_stamp(k * 2 * MS, resend=False) for k in range(4)] == \
        [0, 2 * MS, 4 * MS, 6 * MS]
