"""Files a verb writes and the exit status it ends with: one rule for every `muaori` verb.

A verb checks every output path before it starts its work, so a refusal costs nothing: an
existing file is not overwritten unless the user passed `--force`, a file is never written
over one the verb reads (a module library, a log), the folder it goes in must exist, and a
figure's format must be one matplotlib can write. Each refusal is a MuaoriError: one line
on stderr and exit status BAD_INPUT.
"""
from __future__ import annotations

import argparse
import errno
import os
import tempfile
from pathlib import Path
from typing import Iterable

from ..errors import MuaoriError

# Exit statuses, the same in every verb (documented in `muaori --help`).
DONE = 0           # done as asked
FAILED = 1         # a fault, or a result that misses what was asked (the reason is printed)
BAD_INPUT = 2      # the input cannot be used (one line on stderr says why)
INTERRUPTED = 130  # Ctrl-C (128 + SIGINT), after whatever was recorded is closed cleanly

EXIT_STATUS_HELP = ("exit status: 0 done as asked; 1 a fault, or a result that misses what "
                    "was asked (the reason is printed); 2 bad input (one line on stderr, "
                    "checked before any long work); 130 interrupted before it finished "
                    "(Ctrl-C or SIGTERM; what was recorded is kept). serve-sim, which runs "
                    "until stopped, exits 0 when stopped")

# Figure formats matplotlib's Agg canvas writes (what `savefig` accepts without a GUI).
PLOT_FORMATS = ("png", "pdf", "svg", "svgz", "eps", "ps", "jpg", "jpeg", "tif", "tiff", "webp")


class OutputError(MuaoriError):
    """An output path a verb refuses to write: it exists, its folder does not, or its kind."""


def add_force_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--force", action="store_true",
                        help="overwrite output files that exist already (default: refuse)")


def check_output_file(path: str | os.PathLike | None, option: str, *, force: bool = False,
                      reads: Iterable[str | os.PathLike | None] = (),
                      formats: tuple[str, ...] | None = None) -> Path | None:
    """The path a verb may write for `option` (None when not given), or one OutputError line.

    `reads`: files the verb reads, which the output must never replace (not even with
    --force). `formats`: the file suffixes allowed (without the dot)."""
    if path is None:
        return None
    target = Path(path)
    if formats is not None:
        suffix = target.suffix.lower().lstrip(".")
        if suffix not in formats:
            raise OutputError(f"{option} {target}: "
                              + (f"'.{suffix}' is not a format this command writes"
                                 if suffix else "give the file a format suffix")
                              + f"; use one of .{', .'.join(formats)}")
    for source in reads:
        if source is not None and _same_file(target, Path(source)):
            raise OutputError(f"{option} {target} is the file this command reads; write the "
                              f"result to another file")
        if source is not None and _inside(target, Path(source)):
            raise OutputError(f"{option} {target} is inside {source}, which this command "
                              f"reads (a bag's files are its recording); write the result "
                              f"elsewhere")
    if target.is_dir():
        raise OutputError(f"{option} {target} is a folder; give a file name")
    if target.exists() and not force:
        raise OutputError(f"{option} {target} exists already; pass --force to overwrite it "
                          f"or choose another name")
    parent = target.parent if str(target.parent) else Path(".")
    if not parent.is_dir():
        raise OutputError(f"{option} {target}: folder {parent} does not exist")
    why = _cannot_write(target, parent)
    if why:
        raise OutputError(f"{option} {target}: {why}")
    return target


def _cannot_write(target: Path, parent: Path) -> str | None:
    """Why `target` cannot be written (None if it can), found by trying: os.access says yes
    to root for /sys and /proc, where creating a file fails. An existing file is opened for
    writing without truncating it; a new one is tried as a temporary file beside it."""
    try:
        if target.exists():
            os.close(os.open(target, os.O_WRONLY))
        else:
            handle, probe = tempfile.mkstemp(prefix=".muaori-probe-", dir=parent)
            os.close(handle)
            os.unlink(probe)
    except OSError as exc:
        where = f"file {target}" if target.exists() else f"folder {parent}"
        reason = exc.strerror or str(exc)
        if exc.errno == errno.ENOENT and parent.is_dir():   # /proc: the folder takes no new file
            reason = "it takes no new files"
        return f"cannot write there ({where}: {reason})"
    return None


def check_plot_file(path: str | os.PathLike | None, option: str, *, force: bool = False,
                    reads: Iterable[str | os.PathLike | None] = ()) -> Path | None:
    """check_output_file for a figure: also its format is one the plots can write."""
    return check_output_file(path, option, force=force, reads=reads, formats=PLOT_FORMATS)


def check_link_path(path: str | os.PathLike, option: str,
                    reads: Iterable[str | os.PathLike | None] = ()) -> Path:
    """A symlink a verb creates (serve-sim's ports): an old symlink there is replaced, any
    other file is refused, and so is a file the verb reads."""
    target = Path(path)
    if target.is_symlink():
        return target
    if target.exists():
        raise OutputError(f"{option} {target} exists and is not a symlink; choose another path")
    return check_output_file(target, option, reads=reads)


def check_output_folder(path: str | os.PathLike, option: str, holds: str) -> Path:
    """A folder a verb fills (it may exist, but not as a file, and must not hold `holds`)."""
    folder = Path(path)
    if folder.exists() and not folder.is_dir():
        raise OutputError(f"{option} {folder} is a file, not a folder")
    if (folder / holds).exists():
        raise OutputError(f"{option} {folder} already holds {holds!r}; choose another folder")
    existing = next((p for p in (folder, *folder.parents) if p.exists()), Path("."))
    if not existing.is_dir() or _cannot_write(existing / ".probe", existing):
        raise OutputError(f"{option} {folder}: cannot create it inside {existing}")
    return folder


def files_read(args: argparse.Namespace, *others: str | os.PathLike | None) -> list[Path]:
    """Every file a verb reads, named or implied, which no output of it may replace: the
    design file a design name resolves to, the library (the shipped one when --library is
    not given), a scene with the design, library and parameter files it names, and `others`
    (logs, bags, ports)."""
    from ..model.design import design_file
    from ..paths import config_dir, default_library_path

    reads: list[Path] = [Path(p) for p in others if p is not None]
    design = getattr(args, "design", None)
    if isinstance(design, str):
        reads.append(design_file(design, config_dir() / "designs"))
    if hasattr(args, "library"):
        reads.append(Path(args.library) if args.library else default_library_path())
    scene = getattr(args, "scene", None)
    if isinstance(scene, str) and scene:
        reads += _scene_files(scene)
    return [p for p in reads if p is not None]


def _scene_files(spec: str) -> list[Path]:
    from ..errors import SceneError
    from ..model.design import design_file
    from ..paths import config_dir, default_library_path
    from ..scene import load_scene, scene_path

    try:
        path = scene_path(spec)
        scene = load_scene(path)
    except SceneError:
        return []        # the verb reports the scene's error when it reads it
    files = [path, Path(scene.library) if scene.library else default_library_path(),
             design_file(scene.design, config_dir() / "designs") if scene.design else None]
    for raw in (scene.raw.get("nodes") or {}).values():
        for file in ((raw or {}).get("parameter_files") or []) if isinstance(raw, dict) else []:
            for candidate in (Path(file), config_dir() / file, path.parent / file):
                if candidate.is_file():
                    files.append(candidate)
                    break
    return files


def _inside(target: Path, folder: Path) -> bool:
    """Whether `target` lies in `folder` (a folder a verb reads: a bag), at any depth."""
    try:
        if not folder.is_dir():
            return False
        return target.resolve().is_relative_to(folder.resolve())
    except OSError:
        return False


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False
