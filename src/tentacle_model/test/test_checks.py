"""tentacle_model.checks: one range check, one wording (node parameters use it too)."""
import numpy as np
import pytest

from tentacle_model.checks import check_number, number_fits, number_rule


def test_the_rule_in_words():
    assert number_rule(int, minimum=1) == "an integer >= 1"
    assert number_rule(float, positive=True, maximum=1000) == "a finite number > 0 and <= 1000"
    assert number_rule(float, minimum=0.0, maximum=0.5) == "a finite number >= 0 and <= 0.5"
    assert number_rule(float) == "a finite number"


@pytest.mark.parametrize("value, kind, ok", [
    (3, int, True), (np.int64(3), int, True), (3.0, int, False), (True, int, False),
    (0.5, float, True), (np.float32(0.5), float, True), (2, float, True), (float("nan"), float, False),
    (float("inf"), float, False), ("1", float, False), (None, int, False),
])
def test_what_counts_as_the_kind(value, kind, ok):
    assert number_fits(value, kind) is ok


class OwnError(ValueError):
    pass


def test_the_error_names_the_field_the_rule_the_unit_and_the_value():
    assert check_number("levels", np.int64(6), int, minimum=1) == 6
    assert check_number("rate", 100, positive=True) == 100.0 and isinstance(check_number("rate", 100), float)
    with pytest.raises(ValueError, match=r"^levels: must be an integer >= 1, got 0$"):
        check_number("levels", 0, int, minimum=1)
    with pytest.raises(OwnError, match=r"^board.squares_x: must be an integer >= 3, got 2.5$"):
        check_number("board.squares_x", 2.5, int, minimum=3, error=OwnError)
    with pytest.raises(ValueError, match=r"^period: must be a finite number > 0 \(s\), got -1$"):
        check_number("period", -1, positive=True, unit="s")
