"""Designs of stacked modules and their text form `[2//3;4\\\\6]` (bottom module first)."""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from ..errors import DesignError
from ..yaml_file import read_yaml, unknown_key_message

DELTAS_MM = (2, 3, 4)
CHIRALITY_TEXT = {+1: "//", -1: "\\\\"}
_CHIRALITY_OF = {v: k for k, v in CHIRALITY_TEXT.items()}
# A design file: the design text and what documents it (see config/designs/).
DESIGN_FILE_KEYS = ("design", "name", "source", "note")
_MODULE_RE = re.compile(r"^(?P<delta>[^/\\]*)(?P<chir>//|\\\\)(?P<face>.*)$")


@dataclass(frozen=True, order=True)
class ModuleSpec:
    """One module: panel depth (None = plain Kresling `K`), chirality (+1 `//`, -1 `\\\\`), side."""

    delta_mm: int | None
    chirality: int
    face: int | None

    def __post_init__(self) -> None:
        if self.delta_mm is not None and self.delta_mm not in DELTAS_MM:
            raise DesignError(f"Delta must be K, 2, 3 or 4 (got {self.delta_mm!r})")
        if self.chirality not in CHIRALITY_TEXT:
            raise DesignError(f"chirality must be +1 (//) or -1 (\\\\), got {self.chirality!r}")
        if self.delta_mm is None and self.face is not None:
            raise DesignError("a K module has no modified panel, so no side")
        if self.delta_mm is not None and (self.face is None or not 1 <= self.face <= 6):
            raise DesignError(f"side must be 1..6 (got {self.face!r})")

    @property
    def bistable(self) -> bool:
        return self.delta_mm is not None

    def __str__(self) -> str:
        delta = "K" if self.delta_mm is None else str(self.delta_mm)
        face = "" if self.face is None else str(self.face)
        return f"{delta}{CHIRALITY_TEXT[self.chirality]}{face}"


@dataclass(frozen=True)
class Design:
    """A stack of modules, bottom first. `str(design)` is the canonical text form."""

    modules: tuple[ModuleSpec, ...]

    def __post_init__(self) -> None:
        if not self.modules:
            raise DesignError("a design needs at least one module")

    def __len__(self) -> int:
        return len(self.modules)

    def __iter__(self):
        return iter(self.modules)

    def __str__(self) -> str:
        return "[" + ";".join(str(m) for m in self.modules) + "]"

    @property
    def deltas_mm(self) -> tuple[int, ...]:
        """The distinct panel depths present, increasing: the design's groups."""
        return tuple(sorted({m.delta_mm for m in self.modules if m.delta_mm is not None}))


def parse_module(text: str, position: int = 1) -> ModuleSpec:
    """Parse one module such as `3//6`, `4\\\\2` or `K//`; `position` (1-based) goes into errors.
    A bare `K` (no chirality given) is `K//`, the design text's first chirality."""
    where = f"module {position} {text!r}"
    if text == "K":
        return ModuleSpec(None, +1, None)
    match = _MODULE_RE.match(text)
    if match is None:
        hint = ""
        if "\\" in text:
            hint = (" (a single backslash: quote the design in single quotes so the shell "
                    "keeps both, e.g. '[4\\\\2]')")
        raise DesignError(f"{where}: chirality must be // or \\\\{hint}")
    delta_text, chir_text, face_text = match["delta"], match["chir"], match["face"]
    if delta_text == "K":
        if face_text:
            raise DesignError(f"{where}: a K module has no modified panel; write K// or K\\\\")
        return ModuleSpec(None, _CHIRALITY_OF[chir_text], None)
    if delta_text not in {str(d) for d in DELTAS_MM}:
        raise DesignError(f"{where}: Delta must be K, 2, 3 or 4")
    if face_text not in {str(f) for f in range(1, 7)}:
        raise DesignError(f"{where}: side must be 1..6")
    return ModuleSpec(int(delta_text), _CHIRALITY_OF[chir_text], int(face_text))


def parse_design(text: str) -> Design:
    """Parse the text form `[m1;m2;...]`; errors name the offending module."""
    if not isinstance(text, str):
        raise DesignError(f"a design is a string such as '[2//3;4//6]', got {type(text).__name__}")
    body = text.strip()
    if len(body) < 2 or body[0] != "[" or body[-1] != "]":
        raise DesignError(f"design {text!r}: expected modules in brackets, e.g. '[2//3;4//6]'")
    inner = body[1:-1]
    if not inner:
        raise DesignError(f"design {text!r}: no modules between the brackets")
    return Design(tuple(parse_module(part, i) for i, part in enumerate(inner.split(";"), start=1)))


def design_file(spec: str, designs_dir: Path | None = None) -> Path | None:
    """The file a design spec names (a design YAML file, or a shipped design's file by its
    name), or None for a design text or a name that names no file."""
    if spec.strip().startswith("["):
        return None
    path = Path(spec)
    if not path.is_file() and designs_dir is not None:
        path = designs_dir / f"{spec}.yaml"
    return path if path.is_file() else None


def load_design(spec: str, designs_dir: Path | None = None) -> Design:
    """A design from its text form, a design YAML file, or the name of a shipped design."""
    stripped = spec.strip()
    if stripped.startswith("["):
        return parse_design(stripped)
    path = design_file(spec, designs_dir)
    if path is None:
        shipped = sorted(p.stem for p in designs_dir.glob("*.yaml")) if designs_dir else []
        names = f", or one of the shipped designs: {', '.join(shipped)}" if shipped else ""
        raise DesignError(f"{spec!r} is neither a design text like '[2//3;4//6]' nor a design "
                          f"file{names}")
    data = read_yaml(path, DesignError, "design file")
    if not isinstance(data, dict):
        raise DesignError(f"design file {path}: expected a mapping with a 'design' string")
    unknown = sorted(str(k) for k in data if k not in DESIGN_FILE_KEYS)
    if unknown:   # before the missing key: `desgin:` is a typo, not a missing design
        raise DesignError(f"design file {path}: {unknown_key_message(unknown[0], DESIGN_FILE_KEYS)}")
    if not isinstance(data.get("design"), str):
        raise DesignError(f"design file {path}: expected a 'design' string such as '[2//3;4//6]'")
    try:
        return parse_design(data["design"])
    except DesignError as exc:
        raise DesignError(f"design file {path}: {exc}") from exc
