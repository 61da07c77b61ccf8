"""Pydantic's validation errors of a scenario as one line: the file, the dotted field, and what
is wrong with it (:func:`first_error`)."""

from __future__ import annotations

from pydantic import BaseModel, ValidationError

from coforce.errors import ScenarioError

__all__ = ["first_error"]


_TYPE_TAGS = {
    "float",
    "int",
    "bool",
    "str",
    "list",
    "dict",
    "tilting_plane",
    "moving_sphere",
    "trapezoid",
    "circle",
    "hold",
}


def _loc(loc: tuple) -> str:
    """Dotted field path of a pydantic error location (type tags of unions dropped)."""
    parts: list[str] = []
    for x in loc:
        if isinstance(x, int):
            parts[-1:] = [f"{parts[-1]}[{x}]"] if parts else [f"[{x}]"]
        elif x in _TYPE_TAGS or "[" in str(x) or "(" in str(x) or str(x).startswith("constrained-"):
            continue  # e.g. 'float', 'list[...]', 'function-after[...]' inserted by pydantic
        else:
            parts.append(str(x))
    return ".".join(parts)


def _dotted_head(msg: str, field: str | None) -> bool:
    """Whether ``msg`` starts with ``dotted.field: `` inside ``field`` (the model that checked it)."""
    head, sep, _ = msg.partition(": ")
    if not (
        sep
        and "." in head
        and head.replace(".", "").replace("_", "").replace("[", "").replace("]", "").isalnum()
    ):
        return False
    return field is None or head.startswith(field + ".")


def _tags_at(model, loc: tuple) -> str:
    """The ``type`` values of the tagged tables that the field at ``loc`` of ``model`` accepts."""
    from typing import get_args

    def models_in(tp):
        out, todo = [], [tp]
        while todo:
            t = todo.pop()
            if isinstance(t, type) and issubclass(t, BaseModel):
                out.append(t)
            else:
                todo += [a for a in get_args(t) if a is not type(None)]
        return out

    tps = [model]
    for part in loc:
        if isinstance(part, int):
            continue  # an item of an array of tables: the same models
        nxt = []
        for m in (m for t in tps for m in models_in(t)):
            f = m.model_fields.get(part)
            if f is not None:
                nxt.append(f.annotation)
        if not nxt:
            break
        tps = nxt
    tags = [
        v
        for m in (m for t in tps for m in models_in(t))
        if "type" in m.model_fields
        for v in get_args(m.model_fields["type"].annotation)
    ]
    return ", ".join(repr(t) for t in dict.fromkeys(tags))


def first_error(exc: ValidationError, source: str, model=None) -> ScenarioError:
    errors = exc.errors()
    errors.sort(key=lambda e: e["type"] != "extra_forbidden")  # a misspelt key explains the rest
    err = errors[0]
    f0 = _loc(err["loc"])
    if (
        err["type"] != "extra_forbidden"
    ):  # a union (e.g. a number or a list): the member that looked inside says more
        err = max(
            (
                e
                for e in errors
                if (g := _loc(e["loc"])) == f0 or (f0 and g.startswith((f0 + ".", f0 + "[")))
            ),
            key=lambda e: len(_loc(e["loc"])),
            default=err,
        )
    field = _loc(err["loc"]) or None
    if (
        err["type"] == "extra_forbidden" and err["loc"]
    ):  # the last part is the file's own key, whatever it is called
        head = _loc(err["loc"][:-1])
        field = f"{head}.{err['loc'][-1]}" if head else str(err["loc"][-1])
    msg = err["msg"].removeprefix("Value error, ")
    if err["type"] == "extra_forbidden":
        msg = "unknown key (check its spelling; see the shipped scenarios for the allowed keys)"
    elif err["type"] == "missing":
        msg = "required field is missing"
    elif err["type"] in (
        "union_tag_not_found",
        "union_tag_invalid",
    ):  # a table whose `type` selects its schema
        ctx = err.get("ctx") or {}
        disc = ctx.get("discriminator", "type").strip("'")
        field = f"{field}.{disc}" if field else disc
        tags = ctx.get("expected_tags") or (
            _tags_at(model, err["loc"]) if model is not None else ""
        )
        if err["type"] == "union_tag_not_found":
            msg = f"required field is missing: it selects the table's kind, one of {tags}"
        else:
            msg = f"must be one of {tags}, got {ctx.get('tag')!r}"
    elif err["type"] == "value_error" and _dotted_head(msg, field):
        # model-level checks start their message with the dotted field they are about
        field, _, msg = msg.partition(": ")
    elif (
        "input" in err and not isinstance(err["input"], dict) and err["type"] not in ("model_type",)
    ):
        shown = repr(err["input"])
        msg = f"{msg} (got {shown if len(shown) < 80 else shown[:77] + '...'})"
    n = len(errors)
    if n > 1:
        msg += f" (and {n - 1} more error{'s' if n > 2 else ''})"
    return ScenarioError(msg, source=source, field=field)
