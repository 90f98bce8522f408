"""Contact-state templates reproduce paper 002: the distributions of Tables VIII-XIV from the
training trials of Tables I-VII, and the estimates of the clean 15-region slots of Tables
XV-XVIII."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

import manigraph as mg

# Tables I-VII: per template, the 15 regions (rows) of its five trials (columns).
TRAINING = {
    "primitive1": ["HHHHL", "HHHHL"] + ["NNNNN"] * 13,
    "primitive2": [
        "NNNNN",
        "LLLLL",
        "HHHHH",
        "HHHHH",
        "LLLNN",
        "LLNNN",
        "HHLLL",
        "HHLLL",
        "LLNNN",
        "NNNNN",
        "NNNNN",
        "NNNNN",
        "NNNNN",
        "NNNNN",
        "HHHHH",
    ],
    "primitive3": [
        "HHHHH",
        "HHHHH",
        "HHHHH",
        "HHHHH",
        "LLLNN",
        "HHHHH",
        "HHHHH",
        "LLLLL",
        "LLNNN",
        "HHHHH",
        "LLLLL",
        "LLLLL",
        "NNNNN",
        "LLLLL",
        "NNNNN",
    ],
    "primitive4": ["HHHHH", "NNNNN", "HHHHH", "NNNNN", "NNNNN", "NNNNN", "LLNNN"] + ["NNNNN"] * 8,
    "primitive5": ["HHHHH", "HHHHH", "HHHLL", "HLLNN", "HLLNN"] + ["NNNNN"] * 10,
    "primitive6": [
        "LLLLL",
        "LLLLL",
        "LLLLL",
        "LLLLL",
        "LLNNN",
        "HHHHH",
        "HHHHH",
        "HHHHH",
        "LLLLL",
        "NNNNN",
        "NNNNN",
        "NNNNN",
        "NNNNN",
        "NNNNN",
        "HHHHH",
    ],
    "primitive7": ["NNNNN"] * 15,
}


def trials():
    patterns, labels = [], []
    for label, rows in TRAINING.items():
        assert len(rows) == 15
        for trial in range(5):
            patterns.append(tuple(r[trial] for r in rows))
            labels.append(label)
    return patterns, labels


@pytest.fixture(scope="module")
def templates():
    patterns, labels = trials()
    return mg.ContactTemplates().fit(patterns, labels)


def dist(templates, label):
    return {
        "".join(p): Fraction(v).limit_denominator(10)
        for p, v in templates.distribution(label).items()
    }


def test_distributions_of_tables_viii_to_xiv(templates):
    f = Fraction
    assert dist(templates, "primitive1") == {"HHNNNNNNNNNNNNN": f(4, 5), "LLNNNNNNNNNNNNN": f(1, 5)}
    assert dist(templates, "primitive2") == {
        "NLHHLLHHLNNNNNH": f(2, 5),
        "NLHHLNLLNNNNNNH": f(1, 5),
        "NLHHNNLLNNNNNNH": f(2, 5),
    }
    # Table X prints 3/5 and 2/5, but Table III's trial 3 is a pattern of its own: the counts
    # of the training table are what a correct implementation returns (METHODS §7).
    assert dist(templates, "primitive3") == {
        "HHHHLHHLLHLLNLN": f(2, 5),
        "HHHHLHHLNHLLNLN": f(1, 5),
        "HHHHNHHLNHLLNLN": f(2, 5),
    }
    assert dist(templates, "primitive4") == {"HNHNNNLNNNNNNNN": f(2, 5), "HNHNNNNNNNNNNNN": f(3, 5)}
    assert dist(templates, "primitive5") == {
        "HHHHHNNNNNNNNNN": f(1, 5),
        "HHHLLNNNNNNNNNN": f(2, 5),
        "HHLNNNNNNNNNNNN": f(2, 5),
    }
    assert dist(templates, "primitive6") == {"LLLLLHHHLNNNNNH": f(2, 5), "LLLLNHHHLNNNNNH": f(3, 5)}
    assert dist(templates, "primitive7") == {"N" * 15: 1}


# The slots of Tables XV-XVIII that the paper prints with exactly 15 regions.
CLEAN_SLOTS = [
    ("HHHHNHHLNHLLNLN", "primitive3"),  # XVII 1000-1500, XVIII 500-1000
    ("HHHHLHHLLHLLNLN", "primitive3"),  # XVII 1500-2500, XVIII 1000-2000
    ("N" * 15, "primitive7"),  # the no-contact slots
]


@pytest.mark.parametrize(("pattern", "expected"), CLEAN_SLOTS)
def test_clean_slots_of_tables_xv_to_xviii(templates, pattern, expected):
    assert templates.classify(pattern) == expected
    post = templates.posterior(pattern)
    assert post[expected] == pytest.approx(1.0)
    assert sum(post.values()) == pytest.approx(1.0)


def test_not_recognized_and_the_smoothed_alternative(templates):
    # Table XVI, 3000-3500 ms: a contact on region 2 only matches no template.
    unseen = "NH" + "N" * 13
    assert templates.classify(unseen) is None
    assert templates.posterior(unseen) == {}
    smoothed = templates.smoothed_posterior(unseen, lam=0.1)
    assert sum(smoothed.values()) == pytest.approx(1.0)
    assert templates.classify(unseen, smoothing=0.1) == max(smoothed, key=smoothed.get)
    # Seen patterns keep their exact answer under smoothing.
    assert templates.classify("HHHHLHHLLHLLNLN", smoothing=0.01) == "primitive3"


def test_prior_and_bad_input(templates):
    patterns, labels = trials()
    skewed = mg.ContactTemplates().fit(
        patterns, labels, prior={lab: (10.0 if lab == "primitive5" else 1.0) for lab in set(labels)}
    )
    assert skewed.classify("HHLNNNNNNNNNNNN") == "primitive5"
    with pytest.raises(mg.InvalidParameterError, match="unknown level"):
        templates.classify("X" * 15)
    with pytest.raises(mg.ShapeError, match="15 regions"):
        templates.classify("NNN")
    with pytest.raises(mg.ShapeError, match="labels"):
        mg.ContactTemplates().fit(patterns, labels[:-1])
    with pytest.raises(mg.EmptyInputError):
        mg.ContactTemplates().fit([], [])
    with pytest.raises(mg.InvalidParameterError, match="fit"):
        mg.ContactTemplates().classify("N" * 15)
    with pytest.raises(mg.InvalidParameterError, match="unknown template"):
        templates.distribution("primitive9")
    with pytest.raises(mg.InvalidParameterError, match="no patterns"):
        mg.ContactTemplates().fit(patterns, labels, prior={"ghost": 1.0})


def test_slots_from_raw_tactile_data():
    rng = np.random.default_rng(0)
    # 15 regions at 500 Hz: 500 ms free, 500 ms pinch (regions 1-3 high), 250 ms partial.
    free = rng.uniform(0, 8, (250, 15))
    pinch = rng.uniform(0, 8, (250, 15))
    pinch[:, :2] = rng.uniform(200, 250, (250, 2))
    pinch[:, 2] = rng.uniform(60, 120, 250)
    tail = np.full((125, 15), 20.0)  # the paper's 11-25 gap: above the split at 18
    slots = mg.slot_patterns(np.vstack([free, pinch, tail]))
    assert [("".join(s)) for s in slots] == ["N" * 15, "HHL" + "N" * 12, "L" * 15]
    with pytest.raises(mg.NonFiniteError):
        mg.slot_patterns(np.full((10, 15), np.nan))
    with pytest.raises(mg.EmptyInputError):
        mg.slot_patterns(np.zeros((0, 15)))


def test_task_grammar_from_classified_demonstrations(templates):
    task2 = [
        [
            templates.classify(p)
            for p in ["N" * 15, "HHLNNNNNNNNNNNN", "HHHHNHHLNHLLNLN", "HHHHLHHLLHLLNLN"]
        ],
        [templates.classify(p) for p in ["N" * 15, "HHHHNHHLNHLLNLN", "HHHHLHHLLHLLNLN"]],
    ]
    grammar = mg.TaskGrammar.learn(task2)
    assert grammar.starts == ["primitive7"] and grammar.ends == ["primitive3"]
    assert grammar.check(["primitive7", "primitive5", "primitive3"]) is None
    assert "never followed" in grammar.check(["primitive7", "primitive3", "primitive5"])
    assert "starts with" in grammar.check(["primitive3"])
