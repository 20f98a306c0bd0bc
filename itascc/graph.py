"""``itascc graph``: the task as the paper draws it (its Figs. 2 and 4), with Graphviz.

- the frame tree: world, the robot bases, each robot's joints (one node listing them), the
  links that frames hang on, the object frames (with the pose or the motions that place them);
- each loop o1 -> f1 -> f2 -> o2 in a colour of its own: its three sub-motions as tables of
  their elementary motions, feature coordinates in the loop's colour, uncertainty coordinates
  red; f1 and f2 as small nodes (or the tree's frames when the spec names them);
- the outputs (with their constraint: target, level) on the coordinates they read, the
  measurements (with sigma) on theirs.

The DOT text is written here and laid out by Graphviz's ``dot`` (the Debian package
``graphviz``); no binding is needed.
"""

from __future__ import annotations

import html
import re
import shutil
import subprocess
from pathlib import Path

from itascc.errors import ItasccError
from itascc.spec import expr as ex
from itascc.spec.parse import WORLD, parse_spec
from itascc.spec.schema import Constraint, Motion, Profile, TaskSpec

# one colour a loop (the viewer uses the same list)
LOOP_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b",
                "#e377c2", "#7f7f7f", "#bcbd22")
UNCERTAINTY = "#c00000"
SUB_NAMES = ("o1 \u2192 f1", "f1 \u2192 f2", "f2 \u2192 o2")


def _q(s: str) -> str:
    """A DOT double-quoted ID."""
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _h(s: str) -> str:
    return html.escape(s, quote=True)


def _num(x: float) -> str:
    return f"{x:.4g}"


def _pose_text(xyz: tuple[float, ...], rpy: tuple[float, ...]) -> str:
    parts = []
    if any(xyz):
        parts.append("xyz " + " ".join(_num(v) for v in xyz))
    if any(rpy):
        parts.append("rpy " + " ".join(_num(v) for v in rpy))
    return ", ".join(parts)


def _motion_text(mo: Motion) -> str:
    if mo.kind == "contour":
        return f"contour({mo.amount.text})"
    return f"{mo.kind}({mo.amount.text})"


def _constraint_text(c: Constraint) -> str:
    def val(v: object) -> str:
        if isinstance(v, Profile):
            return v.kind if v.kind != "constant" else _num(v.params[0])
        return v if isinstance(v, str) else _num(float(v))  # type: ignore[arg-type]

    if c.kind == "equal":
        s = f"= {val(c.target)}"
    elif c.kind == "rate":
        s = f"rate {val(c.target)}"
    else:
        s = " ".join(p for p in ((f"\u2265 {_num(c.lower)}" if c.lower is not None else ""),
                                 (f"\u2264 {_num(c.upper)}" if c.upper is not None else "")) if p)
    return f"{s}, level {c.level}"


class _Dot:
    def __init__(self, spec: TaskSpec) -> None:
        self.spec = spec
        self.lines: list[str] = []
        self.ports: dict[str, list[str]] = {}  # coordinate -> ["node:port", ...]
        self.kinds = {**{n: "feature" for lp in spec.loops for n, _ in lp.features},
                      **{c: "uncertainty" for c in spec.uncertainty_coords},
                      **{c: "constant" for c in spec.constants}}
        self.colour_of = {n: LOOP_COLOURS[i % len(LOOP_COLOURS)]
                          for i, lp in enumerate(spec.loops) for n, _ in lp.features}

    def add(self, line: str) -> None:
        self.lines.append("  " + line)

    def _coord_html(self, text: str) -> str:
        """An expression's text with its coordinates coloured."""
        out, last = [], 0
        names = {n.name for n in ex.names(ex.parse(text))}
        for m in re.finditer(r"[A-Za-z_][A-Za-z0-9_.]*", text):
            out.append(_h(text[last:m.start()]))
            w = m.group(0)
            k = self.kinds.get(w) if w in names else None
            if k == "feature":
                out.append(f'<FONT COLOR="{self.colour_of[w]}"><B>{_h(w)}</B></FONT>')
            elif k == "uncertainty":
                out.append(f'<FONT COLOR="{UNCERTAINTY}"><I>{_h(w)}</I></FONT>')
            else:
                out.append(_h(w))
            last = m.end()
        out.append(_h(text[last:]))
        return "".join(out)

    def motion_table(self, node: str, title: str, motions: tuple[Motion, ...], colour: str,
                     inverse: bool = False) -> None:
        """A sub-motion (or a frame's motions) as a table, one row a motion, a port a row."""
        rows = [f'<TR><TD BGCOLOR="{colour}"><FONT COLOR="white"><B>{_h(title)}</B>'
                f'{" (inverse)" if inverse else ""}</FONT></TD></TR>']
        if not motions:
            rows.append('<TR><TD><I>identity</I></TD></TR>')
        for i, mo in enumerate(motions):
            port = f"m{i}"
            for n in ex.names(mo.amount.ast):
                self.ports.setdefault(n.name, []).append(f"{_q(node)}:{port}")
            label = self._coord_html(mo.amount.text)
            kind = "contour" if mo.kind == "contour" else mo.kind
            rows.append(f'<TR><TD PORT="{port}" ALIGN="LEFT">{kind}({label})</TD></TR>')
        self.add(f'{_q(node)} [shape=plain, label=<<TABLE BORDER="1" CELLBORDER="0" '
                 f'CELLSPACING="0" CELLPADDING="3" COLOR="{colour}">{"".join(rows)}</TABLE>>];')

    def frame_node(self, name: str, label: str, **attrs: str) -> None:
        a = {"shape": "ellipse", "label": label, **attrs}
        self.add(f"{_q(name)} [" + ", ".join(f"{k}={_q(v)}" for k, v in a.items()) + "];")

    def edge(self, a: str, b: str, **attrs: str) -> None:
        body = ", ".join(f"{k}={v if k == 'label' and v.startswith('<') else _q(v)}"
                         for k, v in attrs.items())
        self.add(f"{a if ':' in a else _q(a)} -> {b if ':' in b else _q(b)} [{body}];")


def task_dot(spec: TaskSpec) -> str:
    d = _Dot(spec)
    d.add('graph [rankdir=TB, nodesep=0.25, ranksep=0.45, fontname="Helvetica", '
          f'labelloc=t, fontsize=18, label={_q(f"task {spec.name}")}];')
    d.add('node [fontname="Helvetica", fontsize=11];')
    d.add('edge [fontname="Helvetica", fontsize=9, color="#555555"];')
    # --- the frame tree
    d.frame_node(WORLD, "world", shape="doubleoctagon", style="filled", fillcolor="#eeeeee")
    used_links = {f.parent for f in spec.frames if "/" in f.parent}
    for r in spec.robots:
        d.frame_node(r.name, f"{r.name}\n{Path(str(r.urdf)).name}", shape="box3d",
                     style="filled", fillcolor="#dde7f3")
        d.edge(WORLD, r.name, label=_pose_text(r.base.xyz, r.base.rpy))
        jnode = f"{r.name}.joints"
        rows = [f'<TR><TD BGCOLOR="#555555"><FONT COLOR="white"><B>{_h(r.name)} joints'
                '</B></FONT></TD></TR>']
        for i, j in enumerate(r.joints or ()):
            d.ports.setdefault(f"{r.name}.{j}", []).append(f"{_q(jnode)}:j{i}")
            rows.append(f'<TR><TD PORT="j{i}" ALIGN="LEFT">q{i + 1} {_h(j)}</TD></TR>')
        d.add(f'{_q(jnode)} [shape=plain, label=<<TABLE BORDER="1" CELLBORDER="0" '
              f'CELLSPACING="0" CELLPADDING="2" COLOR="#555555">{"".join(rows)}</TABLE>>];')
        d.edge(r.name, jnode, arrowhead="none")
        for link in sorted(lk for lk in used_links if lk.split("/", 1)[0] == r.name):
            d.frame_node(link, link, shape="box", style="rounded,filled", fillcolor="#f3f3f3")
            d.edge(jnode, link)
    for f in spec.frames:
        d.frame_node(f.name, f.name, style="filled", fillcolor="#fff6d5")
        pose = _pose_text(f.offset.xyz, f.offset.rpy)
        if f.motions:
            mnode = f"{f.name}.motion"
            d.motion_table(mnode, f"{f.name}: {pose}" if pose else f.name, f.motions, "#999999")
            d.edge(f.parent, mnode, arrowhead="none")
            d.edge(mnode, f.name)
        else:
            d.edge(f.parent, f.name, label=pose)
    # --- the loops
    for i, lp in enumerate(spec.loops):
        col = LOOP_COLOURS[i % len(LOOP_COLOURS)]
        f1 = lp.f1 or f"{lp.name}.f1"
        f2 = lp.f2 or f"{lp.name}.f2"
        for fn, given in ((f1, lp.f1), (f2, lp.f2)):
            if given is None:
                d.frame_node(fn, fn, shape="circle", style="filled", fillcolor=col,
                             fontcolor="white", fontsize="10", width="0.5", fixedsize="true")
        ends = [(lp.o1, f1), (f1, f2), (f2, lp.o2)]
        given = [lp.f1 is not None, False, lp.f2 is not None]
        for k, ((a, b), sub) in enumerate(zip(ends, lp.sub)):
            title = f"loop {lp.name}: {SUB_NAMES[k]}"
            if given[k]:  # the frame tree gives this sub-motion
                d.edge(a, b, color=col, style="dashed", penwidth="2",
                       label=f"{lp.name}: {SUB_NAMES[k]} (frame tree)", fontcolor=col,
                       constraint="false")
                continue
            if not sub.motions:
                d.edge(a, b, color=col, penwidth="2.5", arrowhead="none", style="bold",
                       label=f"{lp.name}: {SUB_NAMES[k]} = I", fontcolor=col)
                continue
            node = f"{lp.name}.sub{k + 1}"
            d.motion_table(node, title, sub.motions, col, sub.inverse)
            d.edge(a, node, color=col, penwidth="2.5", arrowhead="none")
            d.edge(node, b, color=col, penwidth="2.5")
    # --- outputs and measurements on the coordinates they read
    cons = {c.output: c for c in spec.constraints}
    joint_outputs: dict[str, list[str]] = {}
    for o in spec.outputs:
        if o.joint is not None:
            joint_outputs.setdefault(o.joint.split(".", 1)[0], []).append(o.name)
            continue
        c = cons.get(o.name)
        text = d._coord_html(o.expr.text)
        sub = f'<BR/><FONT POINT-SIZE="9">{_h(_constraint_text(c))}</FONT>' if c else \
            '<BR/><FONT POINT-SIZE="9">(unconstrained)</FONT>'
        d.add(f'{_q("out." + o.name)} [shape=box, style="filled", fillcolor="#fffbe6", '
              f'color="#b8860b", label=<<B>{_h(o.name)}</B> = {text}{sub}>];')
        for n in dict.fromkeys(x.name for x in ex.names(o.expr.ast)):
            for port in d.ports.get(n, [])[:1]:
                d.edge(port, "out." + o.name, style="dotted", color="#b8860b",
                       arrowhead="none", weight="0.5")
    for rname, outs in joint_outputs.items():
        c = cons.get(outs[0])
        node = f"out.q.{rname}"
        label = f"q.{rname} ({len(outs)} rows)\n{_constraint_text(c) if c else ''}"
        d.add(f'{_q(node)} [shape=box, style="filled", fillcolor="#fffbe6", color="#b8860b", '
              f'label={_q(label)}];')
        d.edge(f"{rname}.joints", node, style="dotted", color="#b8860b", arrowhead="none")
    for m in spec.measurements:
        text = d._coord_html(m.expr.text)
        node = f"meas.{m.name}"
        d.add(f'{_q(node)} [shape=note, style="filled", fillcolor="#e6f5e6", color="#2e7d32", '
              f'label=<<B>{_h(m.name)}</B> = {text}<BR/><FONT POINT-SIZE="9">'
              f'\u03c3 {_num(m.sigma)}</FONT>>];')
        for n in dict.fromkeys(x.name for x in ex.names(m.expr.ast)):
            for port in d.ports.get(n, [])[:1]:
                d.edge(port, node, style="dashed", color="#2e7d32", arrowhead="none",
                       weight="0.5")
    return "digraph task {\n" + "\n".join(d.lines) + "\n}\n"


def render(dot: str, fmt: str) -> bytes:
    """Lay the DOT text out with Graphviz's ``dot``."""
    exe = shutil.which("dot")
    if exe is None:
        raise ItasccError("itascc graph needs Graphviz's dot (Debian: apt-get install graphviz)")
    res = subprocess.run([exe, f"-T{fmt}"], input=dot.encode(), capture_output=True,
                         check=False, timeout=120)
    if res.returncode != 0:
        raise ItasccError(f"dot failed: {res.stderr.decode(errors='replace').strip()}")
    out = res.stdout
    if fmt == "svg":  # no DOCTYPE: a reader never fetches the DTD
        out = re.sub(rb"<!DOCTYPE[^>]*>\s*", b"", out, count=1)
    return out


def write_graph(spec_path: str | Path, out: str | Path | None = None) -> Path:
    spec = parse_spec(spec_path)
    path = Path(out) if out else Path(f"{spec.name}.svg")
    fmt = path.suffix.lstrip(".").lower() or "svg"
    dot = task_dot(spec)
    data = dot.encode() if fmt in ("dot", "gv") else render(dot, fmt)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return path
