"""Tests that draw random inputs take their seed from `seeds.get_seed`: fixed unless
$CLAO_TEST_SEED says otherwise, and named with it in every failure message."""
from __future__ import annotations

import re
from pathlib import Path

import pytest
from seeds import DEFAULT_SEED, ENV, get_seed, seed_note

# what draws a fresh seed from the operating system's entropy on every run
FRESH_ENTROPY = re.compile(r"SeedSequence\(\s*\)|default_rng\(\s*(None)?\s*\)|"
                           r"np\.random\.seed\(\s*\)|\.entropy\b|random\.random\(|"
                           r"random\.randint\(|RandomState\(\s*\)|os\.urandom\(|secrets\.")


def test_default_is_fixed(monkeypatch):
    monkeypatch.delenv(ENV, raising=False)
    assert get_seed() == get_seed() == DEFAULT_SEED


def test_environment_chooses(monkeypatch):
    monkeypatch.setenv(ENV, "12345")
    assert get_seed() == 12345
    assert f"{ENV}=12345" in seed_note(12345)


@pytest.mark.parametrize("bad", ["twelve", "-1", str(2**31)])
def test_bad_environment_value_is_named(monkeypatch, bad):
    monkeypatch.setenv(ENV, bad)
    with pytest.raises(ValueError, match=ENV):
        get_seed()


def test_no_test_draws_fresh_entropy():
    here = Path(__file__).resolve().parent
    found = [f"{p.name}:{n}: {line.strip()}"
             for p in sorted(here.glob("*.py")) if p.name != Path(__file__).name
             for n, line in enumerate(p.read_text().splitlines(), 1)
             if FRESH_ENTROPY.search(line)]
    assert not found, "seed these from seeds.get_seed():\n" + "\n".join(found)
