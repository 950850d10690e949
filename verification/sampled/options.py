"""The simulator's options: one field per field of the signal chain's stages, generated from the chain."""

from __future__ import annotations

import textwrap

from servosynth.verification.sampled import chain


class LoopOptions:
    """The signal chain around the digital controller: what a bench has between the sampler and the plant."""

    def __init__(self, **values):
        params = chain.params()
        for p in params:
            object.__setattr__(self, p.name, values.pop(p.name, p.default))
        if values:
            raise TypeError(f"LoopOptions() got an unexpected keyword argument {next(iter(values))!r}")
        for p in params:
            v = getattr(self, p.name)
            if v is p.default:  # a default is valid
                continue
            p.check(v)
            if p.needs and v and getattr(self, p.needs[0]) is None:
                raise ValueError(f"LoopOptions.{p.name} needs {p.needs[0]} ({p.needs[1]})")

    def __setattr__(self, name, value):
        raise AttributeError(f"LoopOptions is frozen: use replace({name}=...)")

    def __delattr__(self, name):
        raise AttributeError("LoopOptions is frozen")

    def _values(self) -> tuple:
        return tuple(getattr(self, p.name) for p in chain.params())

    def __eq__(self, other):
        if not isinstance(other, LoopOptions):
            return NotImplemented
        return self._values() == other._values()

    def __hash__(self):
        return hash(self._values())

    def __repr__(self):
        body = ", ".join(f"{p.name}={getattr(self, p.name)!r}" for p in chain.params())
        return f"LoopOptions({body})"

    def replace(self, **changes) -> LoopOptions:
        """These options with ``changes`` (validated again)."""
        return LoopOptions(**{**self.as_dict(), **changes})

    def as_dict(self) -> dict:
        """Every field, in chain order."""
        return {p.name: getattr(self, p.name) for p in chain.params()}

    @classmethod
    def from_mapping(cls, values) -> LoopOptions:
        """Options from a mapping with these field names (other keys ignored; None means absent)."""
        kw = {}
        for p in chain.params():
            v = values.get(p.name)
            if v is not None:
                kw[p.name] = v
        return cls(**kw)

    def as_mapping(self) -> dict:
        """The options that differ from the defaults (what a spec's ``verification`` section states)."""
        return {p.name: getattr(self, p.name) for p in chain.params() if getattr(self, p.name) != p.default}

    def without(self, *at: str) -> LoopOptions:
        """These options with every stage at the points ``at`` at its defaults (it does not act)."""
        return self.replace(**{p.name: p.default for s in chain.stages(at) for p in s.params})


def _type_name(p: chain.Param) -> str:
    if p.doc_type:
        return p.doc_type
    t = p.type
    if p.optional:
        base = [a for a in getattr(t, "__args__", (t,)) if a is not type(None)]
        return f"{base[0].__name__}, optional"
    return t.__name__


def _doc() -> str:
    flow = textwrap.fill(" -> ".join(s.name for s in chain.stages()) + ".", 100)
    lines = [
        _SUMMARY,
        "",
        "One field per field of the chain's stages (:mod:`servosynth.verification.sampled.chain`), in",
        "signal order; the command a bench logs is taken after the DAC. Keyword arguments only. The stages:",
        "",
        flow,
        "",
        "Parameters",
        "----------",
    ]
    for p in chain.params():
        default = "" if p.optional else f" (default {p.default!r})"
        lines.append(f"{p.name} : {_type_name(p)}")
        text = p.description[0].upper() + p.description[1:] + "."
        if p.details:
            text += " " + p.details
        lines.append(textwrap.fill(text + default, 100, initial_indent="    ", subsequent_indent="    "))
    return "\n".join(lines) + "\n"


_SUMMARY = LoopOptions.__doc__


def _refresh_doc() -> None:
    LoopOptions.__doc__ = _doc()


_refresh_doc()
chain.on_change(_refresh_doc)
