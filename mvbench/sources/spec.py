"""The one grammar of ``--model`` specs: ``KIND:TARGET[:key=value...][:flag...]``.

The text before the first ``:`` is the kind; the rest is cut at ``:``. The target is every part
before the first option, joined again with ``:``, so a Windows drive letter (``trc:C:\\p2s\\x.trc``)
or a ``:`` inside a path stays in the target; every part after it must be an option: ``key=value``
(``key`` a Python identifier; the value may hold ``=`` and ``,`` but not ``:``) or one of the flags
the kind declares (``onnx:`` has ``rgb`` and ``bgr``). A part of a target must not itself look like
an option. The target may be empty (``base``, ``base:config=train.toml``).

``module:pkg.mod:factory:a=1,b=x`` (options after the factory separated by commas) is read as
``module:pkg.mod:factory:a=1:b=x`` (:mod:`mvbench.sources.module`).
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Iterable, Mapping

from mvbench.errors import InputError

_OPTION_RE = re.compile(r"^\s*[A-Za-z_]\w*\s*=")


@dataclasses.dataclass(frozen=True)
class Spec:
    """A parsed model spec.

    Attributes:
        kind: the part before the first ``:`` (the whole text for a bare name such as ``base``).
        target: what the kind reads (a path, a pattern, ``pkg.mod:factory``); ``""`` when absent.
        options: ``key=value`` options as strings and flags as ``True``, in the order written.
        text: the spec as written (error messages name it).
    """

    kind: str
    target: str = ""
    options: Mapping[str, str | bool] = dataclasses.field(default_factory=dict)
    text: str = dataclasses.field(default="", compare=False)

    def __post_init__(self):
        if not self.text:
            object.__setattr__(self, "text", self.format())

    def format(self) -> str:
        """The spec written out again in the colon form (``str(parse_spec(s))`` means what ``s`` does)."""
        opts = [k if v is True else f"{k}={v}" for k, v in self.options.items()]
        return ":".join([self.kind] + ([self.target] if self.target else []) + opts)

    def __str__(self) -> str:
        return self.format()

    def check_options(self, known: Iterable[str]) -> None:
        """:class:`~mvbench.errors.InputError` naming the spec when an option is not in ``known``."""
        known = list(known)
        for key in self.options:
            if key not in known:
                raise InputError(
                    None,
                    f"model spec {self.text!r}: unknown option {key!r}; "
                    f"known: {', '.join(known) if known else 'none'}",
                )


def is_option(part: str, flags: Iterable[str] = ()) -> bool:
    """Whether one ``:``-separated part of a spec is an option (``key=value`` or a flag)."""
    return bool(_OPTION_RE.match(part)) or part.strip() in set(flags)


def parse_spec(text: str, flags: Iterable[str] = ()) -> Spec:
    """``KIND:TARGET[:key=value...][:flag...]`` → :class:`Spec` (the grammar: module docstring).

    Args:
        text: the spec (without a ``NAME=`` label).
        flags: the bare words this kind accepts as options.

    Raises:
        InputError: a part after the first option is neither ``key=value`` nor a flag.
    """
    flags = tuple(dict.fromkeys(flags))
    kind, sep, rest = text.partition(":")
    parts = rest.split(":") if sep else []
    first = next((i for i, p in enumerate(parts) if is_option(p, flags)), len(parts))
    options: dict[str, str | bool] = {}
    for part in parts[first:]:
        key, eq, value = part.partition("=")
        if eq and _OPTION_RE.match(part):
            options[key.strip()] = value.strip()
        elif part.strip() in flags:
            options[part.strip()] = True
        else:
            also = f" (or the flag {'/'.join(flags)})" if flags else ""
            raise InputError(None, f"model spec {text!r}: option {part!r} is not key=value{also}")
    return Spec(kind, ":".join(parts[:first]), options, text)
