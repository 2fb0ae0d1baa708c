"""cdsp tune: leave-one-demonstration-out scores per candidate, the ranking, and the refit of the chosen one."""

import math

import pytest
from test_library import short

from cdsp.exceptions import ParameterError
from cdsp.skills import Candidate, Skill, candidate_grid, read_library, tune_library
from cdsp.skills.tuning import candidate_table, fold_task


def test_the_grid_is_every_combination_without_repeats_and_checked():
    grid = candidate_grid(["cdsp", "cdsp"], [4, 6], [1.0, 2.0, 1.0])
    assert [c.label() for c in grid] == ["cdsp K=4 gamma=1", "cdsp K=4 gamma=2", "cdsp K=6 gamma=1", "cdsp K=6 gamma=2"]
    for bad in ({"methods": ["nope"]}, {"components": [0]}, {"components": [2.5]}, {"gammas": [-1.0]},
                {"gammas": [math.nan]}, {"components": []}):  # fmt: skip
        with pytest.raises(ParameterError, match="expected tune"):
            candidate_grid(**{"methods": ["cdsp"], "components": [4], "gammas": [1.0], **bad})


def test_a_candidate_with_a_failed_or_unconverged_fold_ranks_after_every_complete_one():
    a, b, c = Candidate("cdsp", 4, 1.0), Candidate("cdsp", 6, 1.0), Candidate("cdsp", 8, 1.0)
    folds = {(0, 0): {"score": 1.0, "converged": False}, (0, 1): {"score": 1.0, "converged": True},
             (1, 0): {"score": 9.0, "converged": True}, (1, 1): {"score": 9.0, "converged": True},
             (2, 0): {"error": "FitError: no"}, (2, 1): {"score": 0.1, "converged": True}}  # fmt: skip
    rows = candidate_table([a, b, c], folds, 2)
    assert [row["rank"] for row in rows] == [2, 1, 3]
    assert rows[0]["unconverged_folds"] == 1 and rows[2]["failed_folds"] == 1 and rows[2]["mean"] == math.inf
    assert rows[1]["mean"] == 9.0 and rows[2]["errors"] == ["FitError: no"]


def test_a_fold_never_sees_its_held_out_demonstration():
    skill = short("Angle")
    alone = fold_task(skill, Candidate("cdsp", 3, 1.0), 0, "dtwd", 0)
    # the same fold with the held-out demonstration replaced: the fit is the same, only the score moves
    changed = Skill(skill.name, skill.kind, (short("Sine").demos[0], *skill.demos[1:]), skill.source)
    other = fold_task(changed, Candidate("cdsp", 3, 1.0), 0, "dtwd", 0)
    assert alone["score"] != other["score"] and alone["fold"] == other["fold"] == 0
    assert fold_task(skill, Candidate("cdsp", 3, 1.0), 0, "ori_err", 0)["error"].startswith("the score 'ori_err'")


def test_tune_picks_the_best_held_out_candidate_and_refits_it_on_every_demonstration(tmp_path):
    grid = candidate_grid(["cdsp"], [2, 3], [1.0])
    document = tune_library([short("Angle")], tmp_path / "lib", candidates=grid, jobs=1, progress=False)
    entry = document["skills"]["Angle"]
    tuning = entry["tuning"]
    assert tuning["folds"] == 3 and tuning["score"] == "dtwd" and len(tuning["candidates"]) == 2
    best = min(tuning["candidates"], key=lambda row: row["rank"])
    assert best["mean"] == min(row["mean"] for row in tuning["candidates"])
    assert tuning["chosen"] == best["label"] and entry["fitted"]["n_components"] == best["n_components"]
    assert entry["n_demos"] == 3 and entry["status"] == "ok"  # refitted on all three
    assert document == read_library(tmp_path / "lib")


def test_a_skill_with_one_demonstration_is_reported_not_tuned(tmp_path):
    one = short("Angle", n_demos=1)
    document = tune_library([one], tmp_path / "lib", candidates=candidate_grid(["cdsp"], [3], [1.0]), jobs=1,
                            progress=False)  # fmt: skip
    assert "at least 2 demonstrations" in document["skills"]["Angle"]["error"]
    with pytest.raises(ParameterError, match="tune score"):
        tune_library([one], tmp_path / "lib2", score="rmse", jobs=1, progress=False)
