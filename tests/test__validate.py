"""Property tests of quadlab._validate: what each check accepts, what it refuses, what it says."""

from __future__ import annotations

import math
import re
from typing import Literal, get_args

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from quadlab import _validate as v
from quadlab.params import BoxForm, ControlCost, EulerRates
from quadlab.sizes import N_STATES

finite = st.floats(allow_nan=False, allow_infinity=False)
non_finite = st.sampled_from([math.nan, math.inf, -math.inf, np.float64("nan"), np.inf])
reals = st.one_of(
    finite,
    st.integers(-(10**12), 10**12),
    finite.map(np.float64),
    st.floats(width=32, allow_nan=False, allow_infinity=False).map(np.float32),
    st.integers(-(2**31), 2**31 - 1).map(np.int64),
)
not_numbers = st.one_of(
    st.booleans(),
    st.just(np.True_),
    st.text(max_size=5),
    st.none(),
    st.lists(finite, min_size=1, max_size=3),
    st.dictionaries(st.text(max_size=2), finite, max_size=2),
)
# Field names as they appear in messages: a dotted path, letters and underscores.
field_names = st.from_regex(r"[A-Z][a-z]{0,6}\.[a-z][a-z_]{0,8}", fullmatch=True)


def names_field_and_value(info: pytest.ExceptionInfo, name: str, value) -> None:
    message = str(info.value)
    assert message.startswith(f"{name} must "), message
    assert repr(value) in message, message


# ---------------------------------------------------------------------------------------------
# real, positive, nonnegative
# ---------------------------------------------------------------------------------------------


@given(name=field_names, value=reals)
def test_real_accepts_every_finite_real_and_returns_a_float(name, value):
    out = v.real(name, value)
    assert type(out) is float and out == float(value)


@given(name=field_names, value=st.one_of(non_finite, not_numbers))
def test_real_refuses_bools_text_and_non_finite_values_naming_them(name, value):
    with pytest.raises(ValueError) as info:
        v.real(name, value)
    names_field_and_value(info, name, value)


@given(name=field_names, value=reals)
def test_positive_and_nonnegative_split_the_reals_at_zero(name, value):
    x = float(value)
    for check, ok in ((v.positive, x > 0), (v.nonnegative, x >= 0)):
        if ok:
            assert check(name, value) == x
        else:
            with pytest.raises(ValueError, match=re.escape(f"{name} must be >")) as info:
                check(name, value)
            names_field_and_value(info, name, x)


@given(name=field_names, value=st.one_of(non_finite, not_numbers))
def test_positive_refuses_what_real_refuses(name, value):
    with pytest.raises(ValueError) as info:
        v.positive(name, value)
    names_field_and_value(info, name, value)


# ---------------------------------------------------------------------------------------------
# integer, seed, boolean
# ---------------------------------------------------------------------------------------------


@given(name=field_names, value=st.integers(-1000, 1000), minimum=st.integers(-10, 10))
def test_integer_accepts_whole_numbers_from_the_minimum_on(name, value, minimum):
    for candidate in (value, np.int64(value)):
        if value >= minimum:
            out = v.integer(name, candidate, minimum=minimum)
            assert type(out) is int and out == value
        else:
            with pytest.raises(ValueError, match=re.escape(f"{name} must be >= {minimum}")):
                v.integer(name, candidate, minimum=minimum)


@given(name=field_names, value=st.one_of(finite, not_numbers))
def test_integer_refuses_floats_bools_and_text(name, value):
    with pytest.raises(ValueError) as info:
        v.integer(name, value)
    names_field_and_value(info, name, value)


@given(name=field_names, value=st.integers(0, 2**63 - 1))
def test_seed_accepts_every_nonnegative_integer(name, value):
    assert v.seed(name, value) == value


@given(
    name=field_names,
    value=st.one_of(st.integers(max_value=-1), finite, st.booleans(), st.text(max_size=3)),
)
def test_seed_refuses_negative_fractional_and_other_values(name, value):
    with pytest.raises(ValueError) as info:
        v.seed(name, value)
    names_field_and_value(info, name, value)


@given(name=field_names, flag=st.booleans())
def test_boolean_accepts_python_and_numpy_bools(name, flag):
    assert v.boolean(name, flag) is flag
    assert v.boolean(name, np.bool_(flag)) is flag


@given(name=field_names, value=st.one_of(st.integers(0, 1), st.text(max_size=3), st.none()))
def test_boolean_refuses_numbers_and_text(name, value):
    with pytest.raises(ValueError) as info:
        v.boolean(name, value)
    names_field_and_value(info, name, value)


# ---------------------------------------------------------------------------------------------
# vector, state
# ---------------------------------------------------------------------------------------------


@given(name=field_names, values=st.lists(finite, min_size=1, max_size=15))
def test_vector_returns_a_float_array_of_the_given_length(name, values):
    out = v.vector(name, values, len(values))
    assert out.dtype == float and out.shape == (len(values),)
    np.testing.assert_array_equal(out, values)
    assert v.vector(name, tuple(values)).shape == (len(values),)


@given(name=field_names, values=st.lists(finite, min_size=1, max_size=15), extra=st.integers(1, 3))
def test_vector_refuses_a_wrong_length_and_states_both_shapes(name, values, extra):
    want = len(values) + extra
    with pytest.raises(ValueError, match=re.escape(f"{name} must have shape ({want},)")):
        v.vector(name, values, want)


@given(
    name=field_names,
    values=st.lists(finite, min_size=1, max_size=8),
    index=st.integers(0, 7),
    bad=non_finite,
)
def test_vector_refuses_a_non_finite_entry_and_shows_it(name, values, index, bad):
    values[index % len(values)] = bad
    with pytest.raises(ValueError, match=re.escape(f"{name} must be finite, got [")) as info:
        v.vector(name, values)
    assert repr(float(bad)) in str(info.value)


@given(name=field_names, values=st.lists(st.floats(-1e6, 1e6), min_size=1, max_size=8))
def test_vector_minimum_refuses_the_first_entry_below_it(name, values):
    lowest = min(values)
    if lowest >= 0:
        assert np.all(v.vector(name, values, minimum=0) >= 0)
    else:
        first_bad = next(x for x in values if x < 0)
        with pytest.raises(ValueError, match=re.escape(f"{name} must be >= 0, got {first_bad!r}")):
            v.vector(name, values, minimum=0)


@given(name=field_names, text=st.text(max_size=12))
def test_vector_refuses_text_even_when_it_reads_as_numbers(name, text):
    for value in (text, "1.0", text.encode()):
        with pytest.raises(ValueError) as info:
            v.vector(name, value)
        names_field_and_value(info, name, value)


@given(values=st.lists(finite, min_size=N_STATES, max_size=N_STATES))
def test_state_is_a_vector_of_the_state_size(values):
    np.testing.assert_array_equal(v.state("s0", values), values)
    with pytest.raises(
        ValueError, match=rf"s0 must have shape \({N_STATES},\), got \({N_STATES - 1},\)"
    ):
        v.state("s0", values[:-1])
    with pytest.raises(
        ValueError, match=rf"s0 must have shape \({N_STATES},\), got \(1, {N_STATES}\)"
    ):
        v.state("s0", [values])


# ---------------------------------------------------------------------------------------------
# choices, choice, instance
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("literal", [ControlCost, EulerRates, BoxForm])
def test_choices_are_the_literal_types_arguments_in_order(literal):
    assert v.choices(literal) == get_args(literal)
    for name in v.choices(literal):
        assert v.choice("field", name, literal) == name


@given(
    names=st.lists(
        st.from_regex(r"[a-z_]{1,8}", fullmatch=True), min_size=1, max_size=5, unique=True
    ),
    other=st.one_of(st.text(max_size=8), st.none(), st.integers(), st.booleans()),
    name=field_names,
)
def test_choice_refuses_any_other_value_and_lists_the_literal(names, other, name):
    literal = Literal[tuple(names)]
    assert v.choices(literal) == tuple(names)
    if other in names:
        assert v.choice(name, other, literal) == other
        return
    listed = ", ".join(repr(n) for n in names)
    with pytest.raises(
        ValueError, match=re.escape(f"{name} must be one of {listed}, got {other!r}")
    ):
        v.choice(name, other, literal)


@given(name=field_names, value=st.one_of(st.integers(), st.text(max_size=4), st.none()))
def test_instance_passes_its_type_and_names_the_others(name, value):
    assert v.instance(name, value, type(value)) is value
    with pytest.raises(ValueError, match=re.escape(f"{name} must be a complex")) as info:
        v.instance(name, value, complex)
    assert type(value).__name__ in str(info.value) and repr(value) in str(info.value)


def test_instance_lists_every_allowed_type():
    with pytest.raises(ValueError, match=r"x must be an? int or float, got str: 'a'"):
        v.instance("x", "a", (int, float))
