import json
import math

import pytest

from beck_monitor.core.strict_json import dumps


def _parse_strictly(text: str):
    def refuse(token: str):
        raise ValueError(f'non-standard token {token}')

    return json.loads(text, parse_constant=refuse)


@pytest.mark.parametrize(
    ('value', 'reason'),
    [(math.inf, 'infinite'), (-math.inf, '-infinite'), (math.nan, 'not a number')],
)
def test_a_value_that_is_not_finite_becomes_null_with_its_reason(value, reason):
    assert _parse_strictly(dumps({'margin': value, 'ok': 1.5})) == {
        'margin': None,
        'margin_reason': reason,
        'ok': 1.5,
    }


def test_the_producers_own_reason_is_kept():
    text = dumps(
        {
            'critical_thrust_n': math.inf,
            'critical_thrust_n_reason': 'stable up to the searched load',
        }
    )
    assert _parse_strictly(text) == {
        'critical_thrust_n': None,
        'critical_thrust_n_reason': 'stable up to the searched load',
    }


def test_nested_dicts_and_lists_are_cleaned_and_the_list_key_gets_the_reason():
    text = dumps({'windows': [{'from': 0.0, 'to': math.inf}], 'loads': [1.0, math.nan]})
    assert _parse_strictly(text) == {
        'windows': [{'from': 0.0, 'to': None, 'to_reason': 'infinite'}],
        'loads': [1.0, None],
        'loads_reason': 'not a number',
    }


def test_booleans_and_integers_pass_unchanged():
    assert _parse_strictly(dumps([True, 3, None, 'x'])) == [True, 3, None, 'x']
