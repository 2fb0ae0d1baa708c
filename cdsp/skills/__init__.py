"""Skill libraries: many skills fitted, scored and indexed in one folder, and their hyper-parameters tuned.

- :class:`Skill`, :func:`lasa_skills`, :func:`recording_skills`: what a skill is and where it comes from;
- :func:`fit_library`, :func:`read_library`, :func:`load_skill`: ``cdsp library fit`` / ``info``;
- :func:`tune_library`, :func:`candidate_grid`: ``cdsp tune``.

Every fit, fold and refit is an independent task, run by the built-in pool or by Ray
(``executor=``; :mod:`cdsp.executor`, docs/scale.md). Needs the ``bench`` extra (DTW
distances, progress bars).
"""

from cdsp._extras import require_extra

require_extra("bench", "cdsp.skills (skill libraries and tuning)")

from cdsp.skills.library import fit_library, load_skill, read_library  # noqa: E402
from cdsp.skills.skill import Skill, lasa_skills, recording_skills  # noqa: E402
from cdsp.skills.tuning import Candidate, candidate_grid, tune_library  # noqa: E402

__all__ = ["Candidate", "Skill", "candidate_grid", "fit_library", "lasa_skills", "load_skill", "read_library",
           "recording_skills", "tune_library"]
