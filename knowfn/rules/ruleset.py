"""The result of loading a rule file: a list of knowledge functions that knows its origin."""

from __future__ import annotations

import hashlib
from collections.abc import Iterable

from knowfn.core import Feature, KnowledgeFunction


class RuleSet(list[KnowledgeFunction]):
    """The knowledge functions of one rule file, in file order (imported Python ones first).

    It is a plain ``list`` so it goes wherever a list of functions goes (``Tutor(rule_set)``,
    ``rules_a + rules_b``), and it also carries the file's ``actions`` (index = position),
    every ``features`` object the file can read (imported and inline, dependencies first),
    the ``path``, ``name``, ``description``, ``source_text`` and its ``sha256`` (a run folder
    records them so a result can be traced to the exact rules), and the ``disabled`` rules
    (``enabled: false``: validated, compiled, left out).
    """

    actions: tuple[str, ...]
    features: tuple[Feature, ...]
    path: str | None
    name: str
    description: str
    source_text: str
    sha256: str
    disabled: tuple[KnowledgeFunction, ...]

    def __init__(self, functions: Iterable[KnowledgeFunction] = (), *,
                 actions: Iterable[str] = (), features: Iterable[Feature] = (),
                 path: str | None = None, name: str = "", description: str = "",
                 source_text: str = "", disabled: Iterable[KnowledgeFunction] = ()) -> None:
        super().__init__(functions)
        self.actions = tuple(actions)
        self.features = tuple(features)
        self.path = path
        self.name = name
        self.description = description
        self.source_text = source_text
        self.sha256 = hashlib.sha256(source_text.encode("utf-8")).hexdigest()
        self.disabled = tuple(disabled)

    def empty_reason(self) -> str | None:
        """Why this rule set gives a tutor nothing to do, naming the file and the fix; None
        when it holds a function. ``knowfn check`` accepts such a file (it is valid), but a
        Tutor needs at least one function, and "needs at least one" alone would not say
        which file, nor that its rules are all ``enabled: false``."""
        if len(self):
            return None
        where = f"rule file {self.path}" if self.path else f"rule set {self.name!r}"
        if self.disabled:
            names = [f.name for f in self.disabled]
            shown = ", ".join(names[:8]) + (f", ... ({len(names)} in all)" if len(names) > 8
                                            else "")
            return (f"{where}: every rule is disabled (enabled: false: {shown}), so a tutor "
                    f"has nothing to use; set enabled: true on the rules to use (or remove "
                    f"the 'enabled: false' lines)")
        return (f"{where}: there are no rules (its 'rules:' list is empty or missing), so a "
                f"tutor has nothing to use; add at least one rule (name, when, "
                f"prefer/forbid/allow)")

    def get(self, name: str) -> KnowledgeFunction | None:
        """The function called ``name`` (enabled ones only), or None."""
        return next((f for f in self if f.name == name), None)

    @property
    def guides(self) -> list[KnowledgeFunction]:
        return [f for f in self if f.is_guide]

    @property
    def constrains(self) -> list[KnowledgeFunction]:
        return [f for f in self if not f.is_guide]

    def __repr__(self) -> str:
        return (f"RuleSet({self.name!r}, {len(self)} functions, actions={list(self.actions)}, "
                f"features={[f.name for f in self.features]})")
