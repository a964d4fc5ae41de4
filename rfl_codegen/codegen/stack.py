"""Worst-case stack depth from GCC's call graph (``-fstack-usage -fcallgraph-info=su``, GCC >= 10).

GCC writes one ``.ci`` file per object (VCG): a node per function with its own
frame ("N bytes (static)"), an ``ellipse`` node per function only declared
there, an edge per call.  The depth of a function is its frame plus the
deepest depth of its callees; functions of the C library (``sinf``,
``memset``) have no node with a size and are listed instead of counted.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

_NODE = re.compile(r'node:\s*\{\s*title:\s*"([^"]+)"\s*label:\s*"([^"]*)"([^}]*)\}')
_EDGE = re.compile(r'edge:\s*\{\s*sourcename:\s*"([^"]+)"\s*targetname:\s*"([^"]+)"')
_BYTES = re.compile(r"(\d+) bytes \(([a-z,]+)\)")


@dataclass
class CallGraph:
    frame: dict[str, int] = field(default_factory=dict)  # title -> own frame, bytes
    qualifier: dict[str, str] = field(default_factory=dict)  # title -> static | dynamic | dynamic,bounded
    name: dict[str, str] = field(default_factory=dict)  # title -> function name (clones: name.constprop.isra)
    calls: dict[str, set[str]] = field(default_factory=dict)

    def add_file(self, text: str) -> None:
        for title, label, rest in _NODE.findall(text):
            parts = label.split("\\n")
            m = _BYTES.search(label)
            if m and "ellipse" not in rest:
                self.frame[title] = int(m.group(1))
                self.qualifier[title] = m.group(2)
                self.name[title] = parts[0]
            else:
                self.name.setdefault(title, parts[0].replace("__builtin_", ""))
        for src, dst in _EDGE.findall(text):
            self.calls.setdefault(src, set()).add(dst)

    def worst(self, title: str) -> tuple[int, list[str], set[str], bool]:
        """(bytes, deepest path of titles, library functions reached, bounded) from ``title``."""
        memo: dict[str, tuple] = {}

        def go(t, stack):
            if t in memo:
                return memo[t]
            if t in stack:  # recursion: no bound
                return 0, [t], set(), False
            if t not in self.frame:
                return 0, [], {self.name.get(t, t)}, True
            best, path, ext, ok = 0, [], set(), self.qualifier[t] == "static"
            for c in sorted(self.calls.get(t, ())):
                b, p, e, k = go(c, stack | {t})
                ext |= e
                ok &= k
                if b > best or not path:
                    best, path = b, p
            memo[t] = (self.frame[t] + best, [t] + path, ext, ok)
            return memo[t]

        return go(title, frozenset())


def load_call_graph(ci_files) -> CallGraph:
    g = CallGraph()
    for p in ci_files:
        g.add_file(Path(p).read_text())
    return g


def stack_of(g: CallGraph, function: str) -> dict:
    """The worst path from the exported ``function``: bytes, the path by name, library calls, bounded."""
    b, path, ext, ok = g.worst(function)
    return {"bytes": b, "path": [g.name.get(t, t) for t in path if t in g.frame], "library": sorted(ext),
            "bounded": ok}


__all__ = ["CallGraph", "load_call_graph", "stack_of"]
