"""The manifest of an export folder: what was generated from which model, and the files' hashes.

``DIR/cdsp_export.json`` names the export (its C prefix), the primitive kind and method, the
model file and its SHA-256, the generated functions with their argument sizes, the step
limits, the built library and program, and the SHA-256 of every file written. The Python
loader (:mod:`cdsp.export.library`) reads it to call the library, and checks it against the
files: a model file, a source or a library that changed after the export is refused.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Any

from cdsp.exceptions import ExportError

#: The manifest's file name inside an export folder.
MANIFEST = "cdsp_export.json"
FORMAT_NAME = "cdsp-c-export"
FORMAT_VERSION = 1


def sha256_of(path: Path) -> str:
    """The SHA-256 of a file's bytes, in hex."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


@dataclasses.dataclass(frozen=True)
class Manifest:
    """What ``cdsp_export.json`` records (see the module docstring).

    Attributes:
        name: the C prefix of every generated function.
        kind: the primitive's model-file kind (position, position-sd, orientation, pose).
        method: its learning method.
        certified: whether the model is certified (an uncertified one is exported only on request).
        model_file: the model file's name inside the folder.
        model_sha256: its SHA-256, also compiled into the library.
        entry_points: per generated function, its name and its arguments' names and sizes.
        constants: the header's constants (goal, scales, step limits), as numbers.
        library: the shared library's file name, or None (sources only).
        program: the rollout program's file name, or None.
        files: the SHA-256 of every file written, by name.
        versions: cdsp's and CasADi's versions.
    """

    name: str
    kind: str
    method: str
    certified: bool
    model_file: str
    model_sha256: str
    entry_points: tuple[dict[str, Any], ...]
    constants: dict[str, Any]
    library: str | None
    program: str | None
    files: dict[str, str]
    versions: dict[str, str]

    def entry(self, name: str) -> dict[str, Any]:
        """The description of one generated function.

        Raises:
            ExportError: the export has no such function.
        """
        for entry in self.entry_points:
            if entry["name"] == name:
                return entry
        known = ", ".join(entry["name"] for entry in self.entry_points)
        raise ExportError(f"the export {self.name!r} ({self.kind}) has no function {name!r}; it has {known}")

    def to_dict(self) -> dict[str, Any]:
        return {"format": FORMAT_NAME, "version": FORMAT_VERSION, **dataclasses.asdict(self),
                "entry_points": list(self.entry_points)}  # fmt: skip

    def write(self, directory: Path) -> Path:
        path = directory / MANIFEST
        path.write_text(json.dumps(self.to_dict(), indent=2) + "\n", encoding="utf-8")
        return path

    @classmethod
    def read(cls, directory: Path) -> Manifest:
        """The manifest of an export folder.

        Raises:
            ExportError: no manifest (not an export folder), or an unreadable or foreign one.
        """
        path = Path(directory) / MANIFEST
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ExportError(f"{directory}: not a cdsp export folder (no {MANIFEST}); make one with "
                              "'cdsp export MODEL --to c DIR'", path=directory) from None  # fmt: skip
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ExportError(f"{path}: unreadable export manifest: {exc}", path=path) from None
        if not isinstance(data, dict) or data.get("format") != FORMAT_NAME:
            raise ExportError(f"{path}: not a cdsp export manifest (expected format {FORMAT_NAME!r})", path=path)
        if not isinstance(data.get("version"), int) or data["version"] > FORMAT_VERSION:
            raise ExportError(f"{path}: export format version {data.get('version')!r} is not one this cdsp reads "
                              f"(up to {FORMAT_VERSION}); export the model again", path=path)  # fmt: skip
        fields = {field.name for field in dataclasses.fields(cls)}
        missing = sorted(fields - set(data))
        if missing:
            raise ExportError(f"{path}: corrupt export manifest: missing {', '.join(missing)}", path=path)
        values = {key: data[key] for key in fields}
        values["entry_points"] = tuple(values["entry_points"])
        return cls(**values)
