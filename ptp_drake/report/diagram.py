"""The servo loop as a picture: Graphviz ``dot`` on ``GetGraphvizString`` or a matplotlib fallback."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from ..config import load_scenario
from ..plotting import plot_block_diagram
from ..servo import MakeFreeCameraServoDiagram


def diagram_blocks(diagram) -> tuple[list, list]:
    """Blocks (ordered along the signal flow) and labelled connections of a Drake Diagram.

    Args:
        diagram: a built Diagram.
    Returns:
        (names, [(source name, destination name, "out_port→in_port"), ...]).
    """
    systems = list(diagram.GetSystems())
    edges = []
    for (dst, iport), (src, oport) in diagram.connection_map().items():
        o = src.get_output_port(int(oport)).get_name()
        i = dst.get_input_port(int(iport)).get_name()
        edges.append((src.get_name(), dst.get_name(), o if o == i else f"{o}→{i}"))
    merged: dict = {}
    for src, dst, lab in sorted(edges):  # parallel connections share one arrow ("x, s, e")
        merged.setdefault((src, dst), []).append(lab)
    edges = [(src, dst, ", ".join(labs)) for (src, dst), labs in merged.items()]
    inputs = {s.get_name(): {e[0] for e in edges if e[1] == s.get_name()} for s in systems}
    order: list = []
    placed: set[str] = set()
    pending = [s for s in systems]
    while pending:
        ready = [s for s in pending if inputs[s.get_name()] <= placed]
        if not ready:  # break the loop at a system without direct feedthrough (the plant)
            ready = [next((s for s in pending if not s.HasAnyDirectFeedthrough()), pending[0])]
        s = ready[0]
        order.append(s.get_name())
        placed.add(s.get_name())
        pending.remove(s)
    return order, edges


def render_diagram(path: Path, diagram=None) -> tuple[Path, str]:
    """Render the servo diagram to PNG with ``dot`` (GetGraphvizString) or the matplotlib fallback.

    Args:
        path: PNG file.
        diagram: a Diagram (default: the misaligned corrected/constant loop without loggers).
    Returns:
        (path, "Graphviz dot" or "matplotlib").
    """
    if diagram is None:
        diagram = MakeFreeCameraServoDiagram(load_scenario("misaligned").validate(), "corrected", "constant").diagram
    path.parent.mkdir(parents=True, exist_ok=True)
    dot_src = diagram.GetGraphvizString(max_depth=1)
    path.with_suffix(".dot").write_text(dot_src)
    dot = shutil.which("dot")
    if dot:
        try:
            subprocess.run(
                [dot, "-Tpng", "-o", str(path)], input=dot_src, text=True, check=True, capture_output=True, timeout=60
            )
            return path, "Graphviz dot"
        except (subprocess.SubprocessError, OSError):
            pass
    blocks, edges = diagram_blocks(diagram)
    plot_block_diagram(blocks, edges, path, title=f"{diagram.get_name()} (Drake Diagram)")
    return path, "matplotlib (Graphviz dot not installed)"
