"""Name templates (``"{name}-marked.ply"``, ``tag: "attack={name}"``) without ``str.format``'s reach.

``str.format`` resolves ``{name.__class__}`` and ``{name[0]}`` on the values it is given, which
walks from a file name to any object the value can reach. Templates here take plain fields only:
``{field}``, optionally with a conversion (``!r``) or a format spec (``:>8``) that holds no further
fields; anything else is refused with a :class:`TemplateError` naming the field.
"""

from __future__ import annotations

import string
from collections.abc import Mapping

__all__ = ["TemplateError", "MalformedTemplateError", "template_fields", "check_template", "format_template"]

_FORMATTER = string.Formatter()
_CONVERSIONS = {"r": repr, "s": str, "a": ascii}


class TemplateError(ValueError):
    """A template that is malformed or reaches past its plain fields."""


class MalformedTemplateError(TemplateError):
    """Unbalanced braces: not a template at all (an input path may hold a lone brace)."""


def _pieces(template: str, what: str):
    try:
        return list(_FORMATTER.parse(template))
    except ValueError as exc:
        raise MalformedTemplateError(f"{what} {template!r} is malformed ({exc}); write literal braces as '{{{{' and '}}}}'") from None


def template_fields(template: str, *, what: str = "template") -> list[str]:
    """The field names of *template*, in order.

    Raises
    ------
    TemplateError
        A positional field (``{}``), attribute or index access (``{name.x}``, ``{name[0]}``),
        or a format spec with fields in it (``{name:{width}}``).
    """
    fields = []
    for _, field, spec, _ in _pieces(template, what):
        if field is None:
            continue
        if not field:
            raise TemplateError(f"{what} {template!r} has an empty field '{{}}': name it, e.g. '{{name}}'")
        if not field.isidentifier():
            raise TemplateError(
                f"{what} {template!r}: field '{{{field}}}' uses attribute or index access, which templates do "
                f"not allow; write a plain field such as '{{{_head(field)}}}'")
        if spec and ("{" in spec or "}" in spec):
            raise TemplateError(f"{what} {template!r}: the format spec of '{{{field}}}' may not hold fields ({spec!r})")
        fields.append(field)
    return fields


def _head(field: str) -> str:
    for i, ch in enumerate(field):
        if ch in ".[":
            return field[:i] or "name"
    return field or "name"


def check_template(template: str, allowed=None, *, what: str = "template") -> None:
    """Refuse *template* when it is unsafe (see :func:`template_fields`) or names a field not in *allowed*."""
    fields = template_fields(template, what=what)
    if allowed is not None:
        allowed = list(allowed)
        for field in fields:
            if field not in allowed:
                raise TemplateError(f"{what} {template!r} has an unknown field '{{{field}}}'; "
                                    f"fields: {', '.join('{' + a + '}' for a in allowed)}")


def format_template(template: str, fields: Mapping, *, what: str = "template", keep_unknown: bool = False) -> str:
    """Fill *template* with *fields*, plain fields only.

    Parameters
    ----------
    template : str
        ``"{name}-marked.ply"``; ``{{`` and ``}}`` are literal braces.
    fields : mapping
        Field name -> value.
    what : str
        What the template is, for messages (``"path template"``).
    keep_unknown : bool
        Leave fields not in *fields* as written (tags); otherwise they are an error.

    Raises
    ------
    TemplateError
        Unsafe or unknown fields, or a format spec the value does not take.
    """
    check_template(template, None if keep_unknown else fields, what=what)
    out = []
    for literal, field, spec, conversion in _pieces(template, what):
        out.append(literal)
        if field is None:
            continue
        if field not in fields:
            out.append("{" + field + (f"!{conversion}" if conversion else "") + (f":{spec}" if spec else "") + "}")
            continue
        value = fields[field]
        if conversion:
            value = _CONVERSIONS[conversion](value)
        try:
            out.append(format(value, spec or ""))
        except (ValueError, TypeError) as exc:
            raise TemplateError(f"{what} {template!r}: cannot format '{{{field}}}' with spec {spec!r}: {exc}") from None
    return "".join(out)
