"""Small pure graph helpers over edge lists ``(source, target)``: cycles, topological order,
layering and floating nodes. They know nothing about genomes, so validation and the
compiled networks share them."""

from __future__ import annotations

from collections.abc import Iterable


def _adjacency(edges: Iterable[tuple[int, int]]) -> dict[int, list[int]]:
    out: dict[int, list[int]] = {}
    for s, t in edges:
        out.setdefault(s, []).append(t)
    return out


def topological_order(nodes: Iterable[int], edges: Iterable[tuple[int, int]]) -> list[int]:
    """Nodes in an order where every edge goes forward (Kahn's algorithm, ties broken by
    the smaller id, so the order is deterministic).

    Raises:
        ValueError: the edges form a cycle or name a node not in ``nodes``.
    """
    import heapq

    node_list = sorted(set(nodes))
    indeg = dict.fromkeys(node_list, 0)
    adj: dict[int, list[int]] = {n: [] for n in node_list}
    for s, t in edges:
        if s not in indeg or t not in indeg:
            raise ValueError(f"edge {s}->{t} names a node that does not exist")
        adj[s].append(t)
        indeg[t] += 1
    ready = [n for n in node_list if indeg[n] == 0]
    heapq.heapify(ready)
    order: list[int] = []
    while ready:
        n = heapq.heappop(ready)
        order.append(n)
        for t in adj[n]:
            indeg[t] -= 1
            if indeg[t] == 0:
                heapq.heappush(ready, t)
    if len(order) != len(node_list):
        raise ValueError(
            "cycle among nodes " + ", ".join(str(n) for n in node_list if indeg[n] > 0)
        )
    return order


def find_cycle(nodes: Iterable[int], edges: Iterable[tuple[int, int]]) -> list[int] | None:
    """A cycle as a node list ``[a, b, ..., a]``, or None when the graph is acyclic."""
    adj = _adjacency(edges)
    colour: dict[int, int] = {}  # 1 on the DFS stack, 2 finished
    for root in sorted(set(nodes) | set(adj)):
        if root in colour:
            continue
        path: list[int] = [root]
        iters = [iter(adj.get(root, ()))]
        colour[root] = 1
        while iters:
            nxt = next(iters[-1], None)
            if nxt is None:
                colour[path.pop()] = 2
                iters.pop()
                continue
            state = colour.get(nxt)
            if state == 1:
                return path[path.index(nxt) :] + [nxt]
            if state is None:
                colour[nxt] = 1
                path.append(nxt)
                iters.append(iter(adj.get(nxt, ())))
    return None


def layers(
    sources: Iterable[int], nodes: Iterable[int], edges: Iterable[tuple[int, int]]
) -> dict[int, int]:
    """Depth of every node: 0 for ``sources`` (inputs, bias) and for nodes without incoming
    edges, else one more than the deepest predecessor. Nodes of one depth never feed each
    other, so a network can be evaluated depth by depth.

    Raises:
        ValueError: the graph has a cycle.
    """
    edge_list = list(edges)
    all_nodes = set(nodes) | set(sources)
    order = topological_order(all_nodes, edge_list)
    preds: dict[int, list[int]] = {}
    for s, t in edge_list:
        preds.setdefault(t, []).append(s)
    depth: dict[int, int] = {}
    for n in order:
        p = preds.get(n)
        depth[n] = 0 if not p else 1 + max(depth[s] for s in p)
    return depth


def floating_hidden(
    hidden: Iterable[int], edges: Iterable[tuple[int, int]]
) -> list[tuple[int, str]]:
    """Hidden nodes missing an incoming or an outgoing edge, as ``(id, "incoming" |
    "outgoing")`` in id order."""
    has_in: set[int] = set()
    has_out: set[int] = set()
    for s, t in edges:
        has_out.add(s)
        has_in.add(t)
    bad: list[tuple[int, str]] = []
    for h in sorted(hidden):
        if h not in has_in:
            bad.append((h, "incoming"))
        elif h not in has_out:
            bad.append((h, "outgoing"))
    return bad
