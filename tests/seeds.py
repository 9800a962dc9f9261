"""The seed of the tests that draw random inputs: fixed, so that a failure happens again
on the next run, or `$CLAO_TEST_SEED` to try others. Failure messages carry `seed_note`,
which names the variable and the value that reproduces them."""
from __future__ import annotations

import os

ENV = "CLAO_TEST_SEED"
DEFAULT_SEED = 20240517


def get_seed() -> int:
    """`$CLAO_TEST_SEED` if set (an integer in 0 .. 2**31 - 1), else `DEFAULT_SEED`."""
    text = os.environ.get(ENV, "").strip()
    if not text:
        return DEFAULT_SEED
    try:
        seed = int(text)
    except ValueError:
        raise ValueError(f"${ENV}={text!r} is not an integer; unset it or give one, "
                         f"e.g. {ENV}=12345") from None
    if not 0 <= seed < 2**31:
        raise ValueError(f"${ENV}={seed} is out of range; give 0 .. {2**31 - 1}")
    return seed


def seed_note(seed: int) -> str:
    """What a failure message says about its random inputs: the seed and how to re-run."""
    return f"(seed {seed}; re-run with {ENV}={seed})"
