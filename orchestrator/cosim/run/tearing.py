"""The tear inputs of the plan's feedthrough cycles: a dependency graph's cyclic components
and a small set of inputs whose dependencies, once cut, leave none (``cosim.run.loops``)."""

from __future__ import annotations


def cyclic(deps: dict) -> list[set]:
    """The strongly connected components of the dependency graph that hold a cycle (Tarjan's, iterative)."""
    index: dict[object, int] = {}
    low: dict[object, int] = {}
    stack: list = []
    on: set = set()
    out: list[set] = []
    for root in deps:
        if root in index:
            continue
        work = [(root, iter(deps.get(root, ())))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on.add(root)
        while work:
            node, children = work[-1]
            for child in children:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on.add(child)
                    work.append((child, iter(deps.get(child, ()))))
                    break
                if child in on:
                    low[node] = min(low[node], index[child])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    component = set()
                    while True:
                        n = stack.pop()
                        on.discard(n)
                        component.add(n)
                        if n == node:
                            break
                    if len(component) > 1 or node in deps.get(node, ()):
                        out.append(component)
    return out


def tears(deps: dict, inputs: set) -> list:
    """Of ``inputs`` (the connections' sets), those of the feedthrough cycles, few enough that each is needed
    and enough that, with their dependencies cut, no cycle is left (one per cycle of a ring)."""
    chosen: set = set()
    while components := cyclic(cut(deps, chosen)):
        chosen.add(min(n for n in components[0] if n in inputs))
    for node in sorted(chosen):
        if not cyclic(cut(deps, chosen - {node})):
            chosen.discard(node)
    return sorted(chosen)


def cut(deps: dict, inputs: set) -> dict:
    """The graph without the dependencies of ``inputs``."""
    return {n: set() if n in inputs else d for n, d in deps.items()}
