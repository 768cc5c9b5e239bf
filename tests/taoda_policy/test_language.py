"""Tokenizer and DAIR stage 1 rule parser + τ_hold rule."""

from __future__ import annotations

import pytest

from taoda_policy.errors import TokenizerError
from taoda_policy.routing import hold_rule, parse_arm_intent
from taoda_policy.tokenizer import Tokenizer


def test_unseen_instruction_tokenizes():
    tok = Tokenizer(max_len=8, hash_buckets=64)
    ids, mask = tok.encode("Fetch the zyxquorp, kindly!")
    assert ids.shape == (8,) and mask.sum() == 7  # BOS + fetch, the, zyxquorp, ",", kindly, "!"
    assert ids[0] == 1 and all(2 <= i < tok.vocab_size for i in ids[mask][1:])
    again, _ = Tokenizer(max_len=8, hash_buckets=64).encode("fetch THE zyxquorp , kindly !")
    assert (again == ids).all()  # stable across instances (CRC-32, not salted hash)


def test_long_instruction_truncates():
    ids, mask = Tokenizer(max_len=4).encode("a b c d e f g")
    assert mask.all() and ids.shape == (4,)


@pytest.mark.parametrize("text", ["", "   ", "\n\t"])
def test_empty_instruction_is_an_error(text):
    with pytest.raises(TokenizerError) as exc:
        Tokenizer().encode(text)
    assert str(exc.value) == f"instruction is empty: {text!r}"


RULE_TABLE = [
    # explicit single-arm expressions
    ("Pick up the bottle with your left arm", (1, 0)),
    ("use the LEFT HAND to grab the fruit", (1, 0)),
    ("grasp the cup with the right hand", (0, 1)),
    ("right-arm: pour the tea", (0, 1)),
    ("with your right gripper, take the plate", (0, 1)),
    # dual expressions, and dual precedence
    ("organize the desk with both arms", (1, 1)),
    ("use both hands to lift the tray", (1, 1)),
    ("make tea bimanually", (1, 1)),
    ("a dual-arm handover", (1, 1)),
    ("hold the cup with the left hand and pour with the right hand", (1, 1)),
    ("use the left and right arms", (1, 1)),
    ("with your left arm, and then both arms, move the box", (1, 1)),
    # spatial-only phrasing never routes
    ("pick up the cup on the left", (0, 0)),
    ("move the bottle to the right side of the table", (0, 0)),
    ("place the fruit in the left-hand side drawer", (0, 0)),
    ("grab the plate at the right hand corner", (0, 0)),
    ("turn left and deliver the steamer", (0, 0)),
    ("deliver the steamer basket", (0, 0)),
    ("hand the cup to the courier", (0, 0)),
]


@pytest.mark.parametrize("text,expected", RULE_TABLE)
def test_rule_parser(text, expected):
    assert parse_arm_intent(text) == expected


def test_hold_rule_four_cases():
    assert hold_rule((1, 0), (0, 1), (1, 1), 0.9, 0.2) == ((1, 0), "rule")
    assert hold_rule((0, 0), (0, 1), None, 0.9, 0.2) == ((0, 1), "model")
    assert hold_rule((0, 0), (0, 1), (1, 1), 0.2, 0.2) == ((0, 1), "model")  # p̂ ≤ τ_hold
    assert hold_rule((0, 0), (0, 1), (1, 1), 0.21, 0.2) == ((1, 1), "held")
