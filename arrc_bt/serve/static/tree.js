// The compiled tree as SVG: one row per node, a guard chain (decorators) folded into chips on the row of the
// node it guards; statuses coloured; hover shows the guards' parameters and feedback. Used live and in replay.
"use strict";
const STATUS_COLOUR = {RUNNING: "#e3a600", SUCCESS: "#2e9d4f", FAILURE: "#d33", INVALID: "#aaa"};
const KIND_GLYPH = {selector: "?", sequence: "→", parallel: "⇉", leaf: "●", decorator: "◆"};
const SVG = "http://www.w3.org/2000/svg";

function treeRows(tree) {
  const rows = [];
  (function walk(node, depth, guards, parent) {
    if (node.kind === "decorator" && node.children.length === 1) {
      walk(node.children[0], depth, guards.concat([node]), parent);
      return;
    }
    const index = rows.length;
    rows.push({node, depth, guards, parent});
    for (const c of node.children) walk(c, depth + 1, [], index);
  })(tree, 0, [], -1);
  return rows;
}

function el(name, attrs, text) {
  const e = document.createElementNS(SVG, name);
  for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
  if (text !== undefined) e.textContent = text;
  return e;
}

function shortGuard(name) {
  if (name === "SafetyGate") return "gate";
  return name.replace(/^Plan timeout /, "plan ≤").replace(/^Timeout /, "≤").replace(/^Retry /, "retry ");
}

// flaggedSteps: set of step numbers the validator marked high-risk (their leaves get an orange frame).
function drawTree(container, tree, flaggedSteps) {
  container.textContent = "";
  if (!tree) return;
  const rows = treeRows(tree), H = 22, indent = 22;
  const svg = el("svg", {width: 1100, height: rows.length * H + 8, "data-nodes": rows.length});
  rows.forEach((r, i) => {
    const y = 4 + i * H + H / 2, x = 10 + r.depth * indent;
    if (r.parent >= 0) {
      const py = 4 + r.parent * H + H / 2, px = 10 + rows[r.parent].depth * indent;
      svg.appendChild(el("path", {d: `M${px} ${py + 7} V${y} H${x - 7}`, stroke: "#bbb", fill: "none"}));
    }
    const n = r.node, step = (n.name.match(/^\[(\d+)\]/) || [])[1];
    const flagged = step && flaggedSteps && flaggedSteps.has(Number(step)) && n.kind === "leaf";
    const g = el("g", {class: "node", "data-name": n.name, "data-status": n.status, "data-kind": n.kind,
                       "data-flagged": flagged ? "yes" : "no"});
    g.appendChild(el("rect", {class: "row-bg", x: 0, y: y - H / 2, width: 1100, height: H, fill: "transparent"}));
    g.appendChild(el("circle", {cx: x, cy: y, r: 7, fill: STATUS_COLOUR[n.status] || "#aaa",
                                stroke: flagged ? "#e39b00" : "#fff", "stroke-width": flagged ? 3 : 1}));
    g.appendChild(el("text", {x: x, y: y + 1, "text-anchor": "middle", fill: "#fff", "font-size": 10},
                     KIND_GLYPH[n.kind] || ""));
    let cx = x + 12;
    for (const guard of r.guards) {
      const label = shortGuard(guard.name), w = 8 + label.length * 7;
      g.appendChild(el("rect", {x: cx, y: y - 8, width: w, height: 16, rx: 3, fill: "#fff",
                                stroke: STATUS_COLOUR[guard.status] || "#aaa", "stroke-width": 2,
                                class: "guard", "data-guard": guard.name, "data-status": guard.status}));
      g.appendChild(el("text", {x: cx + 4, y: y + 1, fill: "#334", "font-size": 11}, label));
      cx += w + 4;
    }
    g.appendChild(el("text", {x: cx + 2, y: y + 1, fill: n.status === "INVALID" ? "#777" : "#111",
                              "font-weight": n.status === "RUNNING" ? 700 : 400}, n.name));
    const tip = [n.name + " — " + n.status + (n.note ? " (" + n.note + ")" : "")];
    for (const guard of r.guards)
      tip.push("guard " + guard.name + " — " + guard.status + (guard.note ? " (" + guard.note + ")" : ""));
    if (flagged) tip.push("high-risk step: confirm before it runs when confirmation is on");
    g.appendChild(el("title", {}, tip.join("\n")));
    svg.appendChild(g);
  });
  container.appendChild(svg);
}
