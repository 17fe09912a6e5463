"""Hypothesis strategies shared by the model tests."""
from hypothesis import strategies as st

from muaori_ros.model.design import Design
from muaori_ros.model.design_space import MODULE_CHOICES

module_specs = st.sampled_from(MODULE_CHOICES)


def designs(min_size=1, max_size=15):
    return st.lists(module_specs, min_size=min_size, max_size=max_size).map(lambda ms: Design(tuple(ms)))
