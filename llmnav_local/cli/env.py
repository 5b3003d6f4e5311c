"""Every LLMNAV_* environment setting, checked like an option before any command starts.

A bad value is one `error:` line naming the variable, what it must be and what it was
(`LLMNAV_LOCAL_KV_MAX_MB must be a number of megabytes >= 0 (unset: 2048), got 'lots'`), exit 1.
A name that is no setting of ours (a typo) is one warning line. The parsers are the ones the
program uses later, so the check and the use cannot disagree.
"""
from __future__ import annotations

import difflib
import os
from pathlib import Path

from llmnav_local.errors import UserError
from llmnav_local.fileio import warn


def _folders(name: str) -> None:
    """An os.pathsep list of folders: a missing one is skipped (a search path), a file is an error."""
    for part in os.environ.get(name, "").split(os.pathsep):
        if part and Path(part).exists() and not Path(part).is_dir():
            raise UserError(f"{name} must be folders separated by '{os.pathsep}'; {part} is a file")


def _folder(name: str) -> None:
    """One folder (made if missing). A file there is said by the cache itself (it is optional)."""
    value = os.environ.get(name, "")
    if "\0" in value:
        raise UserError(f"{name} must be a folder path, got {value!r}")


def _file(name: str) -> None:
    value = os.environ.get(name, "")
    if value and not Path(value).is_file():
        what = "a folder, not a models file" if Path(value).is_dir() else "no such models file"
        raise UserError(f"{name}={value}: {what}")


def _threads(name: str) -> None:
    from llmnav_local.llm.config import threads_from_env

    threads_from_env()


def _kv_max(name: str) -> None:
    from llmnav_local.llm.config import kv_max_bytes_from_env

    kv_max_bytes_from_env()


def _sim(name: str) -> None:
    if os.environ.get(name, "").strip():
        from llmnav_local.sim.settings import parse_sim  # raises at import for a bad value, with the same words

        parse_sim(os.environ[name])


def _debug(name: str) -> None:
    value = os.environ.get(name, "").strip()
    if value not in ("", "0", "1"):
        raise UserError(f"{name} must be 1 (show the traceback of an unexpected error) or 0, got {value!r}")


def _language(name: str) -> None:
    value = os.environ.get(name, "").strip()
    if value:
        from llmnav_local.agent.language import load_language  # the loader the agent uses: same errors

        try:
            load_language(value)
        except UserError as exc:
            raise UserError(f"{name}={value}: {exc}") from None


def _lexicon(name: str) -> None:
    value = os.environ.get(name, "").strip()
    if value:
        from llmnav_local.agent.lexicon import load_lexicon  # the loader the agent uses: same errors

        try:
            load_lexicon()
        except UserError as exc:
            raise UserError(f"{name}: {exc} (a WordNet dict folder, or none to turn the lexicon off)") from None


SETTINGS = {
    "LLMNAV_LOCAL_THREADS": _threads,
    "LLMNAV_LOCAL_KV_DIR": _folder,
    "LLMNAV_LOCAL_KV_MAX_MB": _kv_max,
    "LLMNAV_MODELS": _file,
    "LLMNAV_MODEL_DIR": _folders,
    # `run` and `chat` without --model; resolved where it is used, which names it on its first line
    "LLMNAV_MODEL": lambda name: None,
    "LLMNAV_SCENES": _folders,
    "LLMNAV_FAMILIES": _folders,
    "LLMNAV_SIM": _sim,
    "LLMNAV_DEBUG": _debug,
    "LLMNAV_LANGUAGE": _language,
    "LLMNAV_LEXICON": _lexicon,
    "LLMNAV_WHEEL_CACHE": lambda name: None,  # scripts/setup.sh's, not the program's
    "LLMNAV_SETUP_MODELS": lambda name: None,  # scripts/setup.sh's too
}


def check_env(environ: dict | None = None) -> None:
    """Check every LLMNAV_* variable that is set; UserError for the first bad one."""
    environ = os.environ if environ is None else environ
    for name in sorted(n for n in environ if n.startswith("LLMNAV_")):
        check = SETTINGS.get(name)
        if check is None:
            near = difflib.get_close_matches(name, SETTINGS, n=1, cutoff=0.8)
            warn(f"{name} is not a setting of llmnav-local; ignored"
                 + (f" (did you mean {near[0]}?)" if near else f" (settings: {', '.join(SETTINGS)})"))
            continue
        check(name)
