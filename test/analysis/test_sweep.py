"""A sweep run's figures are kept compact and read as the dict they were made from."""

from __future__ import annotations

import math
import pickle
import sys

from precision_stage_ros.analysis.sweep import Figures


def test_figures_read_as_the_dict_they_were_made_from_and_travel_whole():
    made = {"rms_error_um": 6.55, "peak_error_um": 22.4, "settling_time_s": math.inf, "x": math.nan}
    figures = Figures(made)
    assert list(figures) == list(made) and len(figures) == 4
    assert figures["rms_error_um"] == 6.55 and figures.get("nope", -1.0) == -1.0
    assert math.isinf(figures["settling_time_s"]) and math.isnan(figures["x"])
    assert {k: v for k, v in figures.items() if k != "x"} == {
        k: v for k, v in made.items() if k != "x"
    }
    # From a worker to the parent (pickle), the same figures, the names shared again.
    back = pickle.loads(pickle.dumps(figures))
    assert list(back.items())[:3] == list(made.items())[:3] and math.isnan(back["x"])
    assert back._index is figures._index


def test_a_run_s_figures_take_a_fraction_of_a_dict_of_floats():
    made = {f"figure_{i}": 0.1 * i + 1e-9 for i in range(20)}
    Figures(made)  # the names' index, once for every run that has these names
    compact = Figures(made)
    own = sys.getsizeof(compact) + sys.getsizeof(compact._values)
    as_dict = sys.getsizeof(made) + sum(sys.getsizeof(v) for v in made.values())
    assert own < as_dict / 2, (own, as_dict)  # measured: 328 B against 944 B
