"""The options several subcommands declare alike: ``--controller``, ``--set`` and ``--out``,
each defined once (its destination, metavar and kind), the help text each command's own; and
the reading of ``--set``, into values or into a run file."""

from __future__ import annotations

from ..errors import TdcontrolError
from ._common import UsageError, model_free_controllers


def add_controller_option(parser, help: str, *, model_free: bool = False, choices=None,
                          metavar: str | None = "NAME", **kwargs) -> None:
    """``--controller NAME``: a controller by its registry name, into ``args.controller``.

    Args:
        parser: the (sub)command's parser or argument group.
        help: the option's help text.
        model_free: take the TDC family only
            (:func:`~tdcontrol.cli._common.model_free_controllers`, offered by the shell
            completion); else ``choices``, or any name (checked when the run is built).
        metavar: as argparse's (None: the choices are listed in the usage line).
        **kwargs: passed on to ``add_argument`` (``default``).
    """
    if model_free:
        choices = model_free_controllers()
    parser.add_argument("--controller", metavar=metavar, choices=choices, help=help, **kwargs)


def add_set_option(parser, help: str) -> None:
    """``--set KEY=VALUE``, repeatable, into the list ``args.sets`` (VALUE read as TOML by the
    command)."""
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="sets",
                        help=help)


def add_out_option(parser, help: str, **kwargs) -> None:
    """``--out DIR``: the command's output folder, into ``args.out``; ``**kwargs`` passed on to
    ``add_argument`` (``default``, ``type=Path``)."""
    parser.add_argument("--out", metavar="DIR", help=help, **kwargs)


def set_values(sets, allowed=None) -> dict:
    """The ``--set KEY=VALUE`` items ``sets`` as ``{KEY: value}``, each VALUE read as TOML
    (:func:`tdcontrol.cases.run_files.parse_value`), in order.

    Args:
        sets: the ``args.sets`` of :func:`add_set_option`.
        allowed: the keys accepted (an unknown one is an error naming the closest), or None.

    Raises:
        UsageError: an item without ``=`` or without a key.
        TdcontrolError: an unknown key, or a VALUE that does not read (``--set KEY: ...``).
    """
    from .. import _validate as v
    from ..cases import run_files

    values = {}
    for item in sets:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise UsageError(f"--set must be KEY=VALUE, got {item!r}")
        if allowed is not None:
            v.check_no_unknown("--set", [key], allowed, what="key")
        try:
            values[key] = run_files.parse_value(text)
        except TdcontrolError as exc:
            raise TdcontrolError(f"--set {key}: {exc}") from exc
    return values


def load_run_file(path) -> dict:
    """The run file ``path`` as a document whose plant model file (``[plant] file``, relative
    to the run file) is absolute: the document builds from any folder and the copy a command
    writes elsewhere (``run.toml``) still finds the model."""
    from pathlib import Path

    from ..cases import run_files

    doc = run_files.load_document(path)
    plant = doc.get("plant")
    if isinstance(plant, dict) and isinstance(plant.get("file"), str):
        model = Path(plant["file"]).expanduser()
        if not model.is_absolute():
            plant["file"] = str((Path(path).parent / model).resolve())
    return doc


def apply_sets(doc: dict, sets, where: str):
    """The run file ``doc`` with the ``--set`` items ``sets`` applied
    (:func:`tdcontrol.cases.run_files.set_value`), and its configuration.

    Returns:
        ``(doc, cfg)``: the new document and its :class:`~tdcontrol.cases.run_files.RunConfig`.

    Raises:
        TdcontrolError: a bad item, or a document that does not make a run; the message of
            the latter starts with ``where`` (the file's name, or ``after --set``).
    """
    from ..cases import run_files

    for item in sets:
        doc = run_files.set_value(doc, item)
    try:
        return doc, run_files.from_document(doc)
    except TdcontrolError as exc:
        raise TdcontrolError(f"{where}: {exc}") from exc
