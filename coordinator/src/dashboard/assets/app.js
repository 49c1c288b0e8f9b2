// The dashboard page: runs arrive by server-sent events (/api/events) and are drawn as SVG.
// Everything that came from the bus is put into the page with textContent or setAttribute,
// never as markup.
'use strict';

const SVG = 'http://www.w3.org/2000/svg';
const KIND_COLOURS = { passive: '#1f77b4', active: '#d62728', 'semi-active': '#2ca02c' };
const PALETTE = ['#1f77b4', '#d62728', '#2ca02c', '#9467bd', '#ff7f0e', '#17becf', '#8c564b', '#e377c2'];

const runs = new Map(); // run id -> latest view (front kept from the last view that had one)
const ui = new Map(); // study id -> { root, parts..., focus, selected, sort }

function el(tag, attrs, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    // Styles through the CSSOM: the page's policy refuses inline style attributes.
    if (k === 'class') e.className = v; else if (k === 'text') e.textContent = v;
    else if (k === 'style') e.style.cssText = v; else e.setAttribute(k, v);
  }
  for (const c of children) if (c != null) e.append(c);
  return e;
}

function sv(tag, attrs, text) {
  const e = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
  if (text != null) e.textContent = text;
  return e;
}

function fmt(v, digits) {
  if (v == null || !isFinite(v)) return '–';
  const a = Math.abs(v);
  if (a !== 0 && (a < 1e-3 || a >= 1e6)) return v.toExponential(2);
  return v.toFixed(digits == null ? (a >= 100 ? 0 : a >= 10 ? 1 : 3) : digits);
}

function int(v) { return v == null ? '–' : Math.round(v).toLocaleString('en-US'); }

function studyOf(run) { return (run.status && run.status.study) || run.id; }

function labelOf(run) {
  const s = run.status;
  return (s && s.label) || run.kind || (s && s.problem) || run.id.slice(0, 8);
}

function colourOf(run, i) {
  return KIND_COLOURS[run.kind] || PALETTE[(run.status && run.status.job != null ? run.status.job : i) % PALETTE.length];
}

// Ticks at 1, 2 or 5 times a power of ten.
function ticks(lo, hi, n) {
  if (!(hi > lo)) { hi = lo + 1; }
  const raw = (hi - lo) / n, p = Math.pow(10, Math.floor(Math.log10(raw)));
  const step = [1, 2, 5, 10].map(m => m * p).find(s => s >= raw);
  const out = [];
  for (let t = Math.ceil(lo / step) * step; t <= hi + step * 1e-9; t += step) out.push(+t.toPrecision(12));
  return out;
}

function extent(values, pad) {
  let lo = Infinity, hi = -Infinity;
  for (const v of values) { if (v < lo) lo = v; if (v > hi) hi = v; }
  if (!isFinite(lo)) return [0, 1];
  if (hi === lo) { const d = Math.abs(lo) * 0.05 || 1; return [lo - d, hi + d]; }
  const d = (hi - lo) * (pad || 0);
  return [lo - d, hi + d];
}

// A plot frame: axes, grid and labels; returns the svg and scale functions.
function frame(w, h, xr, yr, xlabel, ylabel) {
  const m = { l: 52, r: 18, t: 8, b: 32 };
  const svg = sv('svg', { viewBox: `0 0 ${w} ${h}`, role: 'img' });
  const X = v => m.l + (v - xr[0]) / (xr[1] - xr[0]) * (w - m.l - m.r);
  const Y = v => h - m.b - (v - yr[0]) / (yr[1] - yr[0]) * (h - m.t - m.b);
  for (const t of ticks(xr[0], xr[1], 5)) {
    svg.append(sv('line', { class: 'grid', x1: X(t), x2: X(t), y1: m.t, y2: h - m.b }));
    svg.append(sv('text', { x: X(t), y: h - m.b + 12, 'text-anchor': 'middle' }, fmt(t)));
  }
  for (const t of ticks(yr[0], yr[1], 4)) {
    svg.append(sv('line', { class: 'grid', x1: m.l, x2: w - m.r, y1: Y(t), y2: Y(t) }));
    svg.append(sv('text', { x: m.l - 4, y: Y(t) + 3, 'text-anchor': 'end' }, fmt(t)));
  }
  svg.append(sv('line', { class: 'axis', x1: m.l, x2: w - m.r, y1: h - m.b, y2: h - m.b }));
  svg.append(sv('line', { class: 'axis', x1: m.l, x2: m.l, y1: m.t, y2: h - m.b }));
  svg.append(sv('text', { x: (m.l + w - m.r) / 2, y: h - 4, 'text-anchor': 'middle' }, xlabel));
  svg.append(sv('text', { x: 10, y: (m.t + h - m.b) / 2, 'text-anchor': 'middle', transform: `rotate(-90 10 ${(m.t + h - m.b) / 2})` }, ylabel));
  return { svg, X, Y, m, w, h };
}

const tooltip = document.getElementById('tooltip');
function showTip(evt, lines) {
  tooltip.textContent = lines.join('\n');
  tooltip.hidden = false;
  const x = Math.min(evt.clientX + 14, window.innerWidth - tooltip.offsetWidth - 8);
  const y = Math.min(evt.clientY + 14, window.innerHeight - tooltip.offsetHeight - 8);
  tooltip.style.left = `${Math.max(4, x)}px`;
  tooltip.style.top = `${Math.max(4, y)}px`;
}
function hideTip() { tooltip.hidden = true; }

function pointLines(run, p, k) {
  const f = run.front;
  const lines = [`${labelOf(run)} · front member ${p.i + 1} of ${f.total}`];
  f.objectives.forEach((n, j) => lines.push(`${n} = ${fmt(p.f[j], 4)}`));
  f.constraints.forEach((n, j) => lines.push(`${n} (g) = ${fmt(p.g[j], 4)}`));
  f.variables.forEach((n, j) => lines.push(`${n} = ${fmt(p.x[j], 4)}`));
  if (run.simulable) lines.push('click: time responses');
  return lines;
}

// ---- a study's card ------------------------------------------------------------------------

function card(study) {
  let u = ui.get(study);
  if (u) return u;
  const root = el('section', { class: 'study', 'data-study': study });
  u = {
    root, focus: null, userFocus: false, selected: null, sort: { key: null, dir: 1 },
    title: el('h2'), runsTable: el('div', { class: 'scroll' }), charts: el('div', { class: 'charts' }),
    tabs: el('nav', { class: 'tabs' }), detail: el('div', { class: 'detail' }),
    responses: el('div', { class: 'responses', hidden: '' }),
  };
  u.frontFig = el('figure'); u.hvFig = el('figure');
  u.charts.append(u.frontFig, u.hvFig);
  root.append(u.title, u.runsTable, u.charts, u.tabs, u.detail, u.responses);
  document.getElementById('studies').append(root);
  ui.set(study, u);
  return u;
}

function studyRuns(study) {
  return [...runs.values()].filter(r => studyOf(r) === study)
    .sort((a, b) => ((a.status && a.status.job) || 0) - ((b.status && b.status.job) || 0) || a.first_seen_s - b.first_seen_s);
}

function render(study) {
  const list = studyRuns(study);
  const u = card(study);
  if (!list.length) { u.root.remove(); ui.delete(study); return; }
  list.forEach((r, i) => { r.colour = colourOf(r, i); });
  if (!u.userFocus || !list.some(r => r.id === u.focus)) {
    const live = list.filter(r => r.phase === 'running');
    u.focus = (live.length ? live[live.length - 1] : list[list.length - 1]).id;
  }
  const s0 = list[0].status;
  u.title.replaceChildren(
    document.createTextNode(s0 ? s0.problem.replace(/-(passive|active|semi-active)$/, '') : 'run'),
    document.createTextNode(' '),
    el('span', { class: 'id', text: study === list[0].id ? `run ${study.slice(0, 8)}` : `study ${study.slice(0, 8)}` }));
  renderRunsTable(u, list);
  renderFront(u, list);
  renderHv(u, list);
  renderTabs(u, list, study);
  renderDetail(u, runs.get(u.focus), study);
}

function renderRunsTable(u, list) {
  const head = el('tr', {}, ...['run', 'state', 'generation', 'evaluations', 'eval/s', 'HV', 'feasible', 'workers']
    .map((h, i) => el('th', { class: i >= 2 ? 'num' : '', text: h, title: h === 'HV' ? 'hypervolume' : '' })));
  const rows = list.map(r => {
    const s = r.status || {};
    const phase = s.stalled && r.phase === 'running' ? 'stalled' : r.phase;
    const frac = s.generations ? s.generation / s.generations : 0;
    const budget = s.evaluation_budget;
    return el('tr', { class: 'run-row', 'data-run': r.id, 'data-phase': r.phase },
      el('td', {}, el('span', { class: 'swatch', style: `background:${r.colour}` }), document.createTextNode(labelOf(r))),
      el('td', { title: r.phase === 'lost' ? 'vanished from the bus before its last generation' : '' },
        el('span', { class: `phase ${phase}`, text: phase })),
      el('td', { class: 'num' },
        el('span', { class: 'generation', 'data-generation': s.generation == null ? '' : String(s.generation), text: `${int(s.generation)} / ${int(s.generations)}` }),
        el('span', { class: 'bar' }, el('span', { style: `width:${Math.round(100 * Math.min(1, frac))}%` }))),
      el('td', { class: 'num', text: `${int(s.evaluations)}${budget ? ' / ' + int(budget) : ''}` }),
      el('td', { class: 'num', title: `mean over the run ${fmt(s.evaluations_per_s_mean)}`, text: r.phase === 'running' && r.rate != null ? fmt(r.rate, 0) : fmt(s.evaluations_per_s_mean, 0) }),
      el('td', { class: 'num', text: fmt(s.hypervolume, 4) }),
      el('td', { class: 'num', text: int(s.n_feasible) }),
      el('td', { class: 'num', text: int(s.workers) }));
  });
  u.runsTable.replaceChildren(el('table', { class: 'runs' }, el('thead', {}, head), el('tbody', {}, ...rows)));
}

function renderFront(u, list) {
  const withFront = list.filter(r => r.front && r.front.points.length);
  const names = withFront.length ? withFront[0].front.objectives : ['f1', 'f2'];
  const pts = withFront.flatMap(r => r.front.points);
  const xr = extent(pts.map(p => p.f[0]), 0.05), yr = extent(pts.map(p => p.f[1] != null ? p.f[1] : 0), 0.05);
  const fr = frame(520, 300, xr, yr, names[0], names[1] || '');
  fr.svg.classList.add('front');
  let legendY = fr.m.t + 12;
  for (const r of withFront) {
    const g = sv('g', { 'data-run': r.id });
    r.front.points.forEach((p, k) => {
      const c = sv('circle', { class: 'point', 'data-run': r.id, 'data-index': k, cx: fr.X(p.f[0]), cy: fr.Y(p.f[1] != null ? p.f[1] : 0), r: 3.6, fill: r.colour });
      c.addEventListener('mousemove', e => showTip(e, pointLines(r, p, k)));
      c.addEventListener('mouseleave', hideTip);
      c.addEventListener('click', () => select(u, r.id, k));
      g.append(c);
    });
    fr.svg.append(g);
    const chosen = r.front.chosen != null ? r.front.points.findIndex(p => p.i === r.front.chosen) : -1;
    if (chosen >= 0) {
      const p = r.front.points[chosen];
      fr.svg.append(sv('circle', { class: 'chosen-mark', cx: fr.X(p.f[0]), cy: fr.Y(p.f[1]), r: 7 }));
    }
    const shown = r.front.points.length < r.front.total ? `${r.front.points.length} of ${r.front.total}` : `${r.front.total}`;
    fr.svg.append(sv('rect', { x: fr.w - 165, y: legendY - 8, width: 9, height: 9, fill: r.colour }));
    fr.svg.append(sv('text', { x: fr.w - 152, y: legendY }, `${labelOf(r)}: ${shown} designs`));
    legendY += 14;
  }
  if (u.selected) {
    const r = runs.get(u.selected.run);
    const p = r && r.front && r.front.points[u.selected.index];
    if (p) fr.svg.append(sv('circle', { class: 'selected-mark', cx: fr.X(p.f[0]), cy: fr.Y(p.f[1]), r: 8 }));
  }
  const caption = withFront.length ? 'Current non-dominated feasible fronts (hover: the design; click: its time responses; ring: chosen design)' : 'No front yet';
  u.frontFig.replaceChildren(fr.svg, el('figcaption', { text: caption }));
}

function renderHv(u, list) {
  const curves = list.filter(r => r.curve && r.curve.length);
  const all = curves.flatMap(r => r.curve);
  const xr = extent(all.map(p => p[0])), yr = extent(all.map(p => p[1]), 0.05);
  const fr = frame(520, 300, [0, Math.max(xr[1], 1)], yr, 'evaluations', 'hypervolume');
  fr.svg.classList.add('hv');
  for (const r of curves) {
    const d = r.curve.map((p, i) => `${i ? 'L' : 'M'}${fr.X(p[0]).toFixed(1)},${fr.Y(p[1]).toFixed(1)}`).join('');
    fr.svg.append(sv('path', { class: 'trace', d, stroke: r.colour }));
  }
  u.hvFig.replaceChildren(fr.svg, el('figcaption', { text: 'Hypervolume against evaluations (each run normalised by its own first feasible designs)' }));
}

function renderTabs(u, list, study) {
  u.tabs.replaceChildren(...list.map(r => {
    const b = el('button', { class: r.id === u.focus ? 'active' : '', 'data-run': r.id, text: labelOf(r) });
    b.addEventListener('click', () => { u.focus = r.id; u.userFocus = true; render(study); });
    return b;
  }));
}

function fact(label, value, bad) {
  return el('span', { class: bad ? 'bad' : '' }, document.createTextNode(`${label} `), el('b', { text: String(value) }));
}

function renderDetail(u, r, study) {
  if (!r) { u.detail.replaceChildren(); return; }
  const s = r.status || {};
  const bus = s.bus;
  const parts = [];
  const facts = el('div', { class: 'facts' });
  if (bus) {
    const requeued = Object.values(bus.requeued).reduce((a, b) => a + b, 0);
    facts.append(fact('worker deaths', bus.deaths == null ? '–' : bus.deaths, bus.deaths > 0),
      fact('re-queued', requeued, requeued > 0), fact('refused', bus.refused_total, bus.refused_total > 0),
      fact('late', bus.late), fact('duplicates', bus.duplicates), fact('copies', bus.speculated),
      fact('mismatches', bus.mismatches, bus.mismatches > 0), fact('poisoned', bus.poisoned, bus.poisoned > 0));
  }
  facts.append(fact('failed candidates', s.failed == null ? '–' : s.failed, s.failed > 0),
    fact('malformed messages', r.malformed, r.malformed > 0),
    fact('unverified messages', r.unverified, r.unverified > 0));
  parts.push(facts);
  if (bus) {
    const why = [];
    for (const [k, v] of Object.entries(bus.requeued)) if (v) why.push(`${k} ${v}`);
    if (why.length) parts.push(el('div', { class: 'note', text: `re-queued: ${why.join(', ')}` }));
    const refused = Object.entries(bus.refused).map(([k, v]) => `${k} ${v}`);
    if (refused.length) parts.push(el('div', { class: 'note', text: `refused: ${refused.join(', ')}` }));
  }
  parts.push(renderWorkers(r));
  if (r.front && r.front.chosen != null) parts.push(renderChosen(u, r));
  if (r.front && r.front.points.length) {
    parts.push(el('h3', { text: `Design variables of the ${labelOf(r)} front (parallel coordinates)` }), renderParallel(u, r));
    parts.push(renderFrontTable(u, r, study));
  }
  u.detail.replaceChildren(...parts);
}

function renderWorkers(r) {
  const bus = r.status && r.status.bus;
  const wrap = el('div');
  if (!bus || bus.workers_present == null) {
    wrap.append(el('p', { class: 'note', text: 'No worker information from this run (in-process or older coordinator).' }));
    return wrap;
  }
  const listed = bus.workers.length;
  wrap.append(el('h3', { text: `Workers: ${bus.workers_present} present${listed < bus.workers_present ? ` (${listed} busiest shown)` : ''}` }));
  const head = el('tr', {}, ...['worker', 'leases', 'candidates leased', 'results', 'results/s']
    .map((h, i) => el('th', { class: i ? 'num' : '', text: h })));
  const rows = bus.workers.map(w => el('tr', { 'data-worker': w.name },
    el('td', { text: w.name }), el('td', { class: 'num', text: int(w.leases) }),
    el('td', { class: 'num', text: int(w.candidates_leased) }), el('td', { class: 'num', text: int(w.results) }),
    el('td', { class: 'num', text: fmt(w.results_per_s, 1) })));
  wrap.append(el('div', { class: 'scroll' }, el('table', { class: 'workers', 'data-run': r.id }, el('thead', {}, head), el('tbody', {}, ...rows))));
  return wrap;
}

function renderChosen(u, r) {
  const f = r.front;
  const k = f.points.findIndex(p => p.i === f.chosen);
  const box = el('div', { class: 'chosen', 'data-run': r.id });
  box.append(el('b', { text: `Chosen design (${f.pick || 'pick'}): front member ${f.chosen + 1} of ${f.total}` }));
  if (k >= 0) {
    const p = f.points[k];
    box.append(el('div', { text: f.objectives.map((n, j) => `${n} ${fmt(p.f[j], 4)}`).join(' · ') }));
    box.append(el('div', { class: 'note', text: f.variables.map((n, j) => `${n} ${fmt(p.x[j], 4)}`).join(' · ') }));
    if (r.simulable) {
      const b = el('button', { text: 'time responses' });
      b.addEventListener('click', () => select(u, r.id, k));
      box.append(b);
    }
  }
  return box;
}

function renderParallel(u, r) {
  const f = r.front;
  const axes = f.variables.map((n, j) => ({ name: n, get: p => p.x[j] }))
    .concat(f.objectives.map((n, j) => ({ name: n, get: p => p.f[j], objective: true })));
  const w = Math.max(560, axes.length * 62), h = 250, m = { l: 34, r: 34, t: 22, b: 58 };
  const svg = sv('svg', { class: 'parallel', viewBox: `0 0 ${w} ${h}`, 'data-run': r.id });
  // Not narrower than its names need, nor magnified beyond legibility in a wide card.
  svg.style.minWidth = `${w}px`;
  svg.style.maxWidth = `${Math.round(w * 1.4)}px`;
  const X = i => m.l + i * (w - m.l - m.r) / Math.max(1, axes.length - 1);
  const ranges = axes.map(a => extent(f.points.map(a.get)));
  const Y = (i, v) => h - m.b - (v - ranges[i][0]) / (ranges[i][1] - ranges[i][0]) * (h - m.t - m.b);
  axes.forEach((a, i) => {
    svg.append(sv('line', { class: 'axis', x1: X(i), x2: X(i), y1: m.t, y2: h - m.b }));
    svg.append(sv('text', { x: X(i), y: m.t - 8, 'text-anchor': 'middle' }, fmt(ranges[i][1])));
    svg.append(sv('text', { x: X(i), y: h - m.b + 12, 'text-anchor': 'middle' }, fmt(ranges[i][0])));
    // Names alternate between two rows, so that neighbours do not run into each other.
    svg.append(sv('text', { x: X(i), y: h - m.b + 28 + (i % 2) * 14, 'text-anchor': 'middle', 'font-weight': a.objective ? 'bold' : 'normal' }, a.name));
  });
  const sel = u.selected && u.selected.run === r.id ? u.selected.index : -1;
  const lines = f.points.map((p, k) => {
    const d = axes.map((a, i) => `${i ? 'L' : 'M'}${X(i).toFixed(1)},${Y(i, a.get(p)).toFixed(1)}`).join('');
    const line = sv('path', { class: `pc-line${k === sel ? ' selected' : ''}`, d, stroke: r.colour });
    line.addEventListener('mousemove', e => showTip(e, pointLines(r, p, k)));
    line.addEventListener('mouseleave', hideTip);
    line.addEventListener('click', () => select(u, r.id, k));
    return line;
  });
  // The selected line last, on top.
  if (sel >= 0) lines.push(lines.splice(sel, 1)[0]);
  svg.append(...lines);
  return el('div', { class: 'scroll' }, svg);
}

function renderFrontTable(u, r, study) {
  const f = r.front;
  const cols = [{ name: '#', get: p => p.i + 1 }]
    .concat(f.variables.map((n, j) => ({ name: n, get: p => p.x[j] })))
    .concat(f.objectives.map((n, j) => ({ name: n, get: p => p.f[j] })))
    .concat(f.constraints.map((n, j) => ({ name: `g ${n}`, get: p => p.g[j] })));
  const order = f.points.map((p, k) => k);
  const key = u.sort.key != null && u.sort.key < cols.length ? u.sort.key : null;
  if (key != null) order.sort((a, b) => u.sort.dir * (cols[key].get(f.points[a]) - cols[key].get(f.points[b])));
  const head = el('tr', {}, ...cols.map((c, i) => {
    const th = el('th', { class: 'num', text: c.name + (i === key ? (u.sort.dir > 0 ? ' ▲' : ' ▼') : '') });
    th.addEventListener('click', () => { u.sort = { key: i, dir: u.sort.key === i ? -u.sort.dir : 1 }; render(study); });
    return th;
  }));
  const sel = u.selected && u.selected.run === r.id ? u.selected.index : -1;
  const rows = order.map(k => {
    const p = f.points[k];
    const tr = el('tr', { class: k === sel ? 'selected' : '', 'data-index': k },
      ...cols.map((c, i) => el('td', { class: 'num', text: i ? fmt(c.get(p), 4) : String(c.get(p)) })));
    tr.addEventListener('click', () => select(u, r.id, k));
    return tr;
  });
  const shown = f.points.length < f.total ? ` (${f.points.length} of ${f.total} shown, evenly spread)` : '';
  const link = el('a', { class: 'button', href: `/api/front.csv?run=${encodeURIComponent(r.id)}`, download: `front-${r.id.slice(0, 8)}.csv`, text: 'download CSV' });
  return el('div', {},
    el('h3', {}, document.createTextNode(`Front of ${labelOf(r)}, generation ${f.generation}: ${f.total} designs${shown} `), link),
    el('div', { class: 'front-table' }, el('table', { class: 'front-rows', 'data-run': r.id }, el('thead', {}, head), el('tbody', {}, ...rows))));
}

// ---- a clicked design's time responses ---------------------------------------------------------

async function select(u, runId, index) {
  u.selected = { run: runId, index };
  const r = runs.get(runId);
  render(studyOf(r));
  const p = r.front.points[index];
  u.responses.hidden = false;
  const title = el('h3', { text: `Time responses of ${labelOf(r)} front member ${p.i + 1} (simulated by the dashboard with the run's scenario)` });
  if (!r.simulable) {
    u.responses.replaceChildren(title, el('p', { class: 'note', text: 'This run is not a suspension problem (or its scenario is not known yet): no time responses.' }));
    return;
  }
  u.responses.replaceChildren(title, el('p', { class: 'note', text: 'simulating…' }));
  let data;
  try {
    const res = await fetch(`/api/simulate?run=${encodeURIComponent(runId)}&point=${index}`);
    if (!res.ok) throw new Error(await res.text());
    data = await res.json();
  } catch (e) {
    u.responses.replaceChildren(title, el('p', { class: 'warn', text: `could not simulate: ${e.message}` }));
    return;
  }
  if (!u.selected || u.selected.run !== runId || u.selected.index !== index) return;
  const peaks = data.objectives.map(o => `${o.name} ${fmt(o.value, 4)}`).join(' · ');
  const grid = el('div', { class: 'grid2' }, ...data.panels.map(panel => responseChart(panel)));
  u.responses.replaceChildren(title, el('p', { class: 'note', text: `simulated: ${peaks}` }), grid);
}

const CORNER_COLOURS = ['#1f77b4', '#ff7f0e', '#2ca02c', '#9467bd'];

function responseChart(panel) {
  const all = panel.series.flatMap(s => s.points);
  const refs = [panel.limit, panel.paper].filter(v => v != null);
  const hi = Math.max(...all.map(p => Math.abs(p[1])), ...refs) * 1.08 || 1;
  const tr = extent(all.map(p => p[0]));
  const fr = frame(460, 220, tr, [-hi, hi], 'time (s)', `${panel.title} (${panel.unit})`);
  fr.svg.classList.add('response');
  fr.svg.setAttribute('data-key', panel.key);
  const ref = (v, cls, label) => {
    for (const s of [1, -1]) fr.svg.append(sv('line', { class: cls, x1: fr.m.l, x2: fr.w - fr.m.r, y1: fr.Y(s * v), y2: fr.Y(s * v) }));
    fr.svg.append(sv('text', { x: fr.w - fr.m.r - 2, y: fr.Y(v) - 3, 'text-anchor': 'end', fill: cls === 'limit' ? '#c0392b' : '#7d3c98' }, label));
  };
  if (panel.limit != null) ref(panel.limit, 'limit', `limit ±${fmt(panel.limit)} ${panel.unit}`);
  if (panel.paper != null) ref(panel.paper, 'paper', `paper's chosen peak ${fmt(panel.paper)}`);
  panel.series.forEach((s, i) => {
    const d = s.points.map((p, k) => `${k ? 'L' : 'M'}${fr.X(p[0]).toFixed(1)},${fr.Y(p[1]).toFixed(1)}`).join('');
    fr.svg.append(sv('path', { class: 'trace', d, stroke: panel.series.length > 1 ? CORNER_COLOURS[i % 4] : '#1d2b3e' }));
  });
  const peak = Math.max(...panel.series.map(s => Math.abs(s.peak)));
  const caption = el('figcaption', { text: `${panel.title}: peak ${fmt(peak, 4)} ${panel.unit} ` });
  if (panel.series.length > 1) {
    panel.series.forEach((s, i) => caption.append(el('span', { class: 'swatch', style: `background:${CORNER_COLOURS[i % 4]}` }), document.createTextNode(`${s.name}  `)));
  }
  return el('figure', {}, fr.svg, caption);
}

// ---- the feed --------------------------------------------------------------------------------

let fresh = false; // the next update is a whole picture (the stream was (re)opened)

function applyUpdate(update) {
  const touched = new Set();
  if (fresh) {
    // A restarted dashboard knows nothing of the runs it has not seen again.
    fresh = false;
    const ids = new Set(update.runs.map(v => v.id));
    for (const [id, run] of runs) if (!ids.has(id)) { touched.add(studyOf(run)); runs.delete(id); }
  }
  const bus = update.bus;
  document.getElementById('bus-dot').classList.toggle('on', !!bus.connected);
  document.getElementById('bus-text').textContent = bus.description || '';
  document.getElementById('malformed').textContent = String(bus.malformed);
  document.getElementById('unverified').textContent = String(bus.unverified);
  document.getElementById('runs-refused').textContent = String(bus.runs_refused);
  for (const view of update.runs) {
    const old = runs.get(view.id);
    if (old) touched.add(studyOf(old));
    const next = Object.assign({}, view);
    if (!('front' in view)) next.front = old ? old.front : null;
    runs.set(view.id, next);
    touched.add(studyOf(next));
  }
  for (const id of update.removed) {
    const old = runs.get(id);
    if (old) { touched.add(studyOf(old)); runs.delete(id); }
  }
  for (const study of touched) render(study);
  document.getElementById('empty').hidden = runs.size > 0;
}

function connect() {
  const source = new EventSource('/api/events');
  source.onopen = () => { fresh = true; };
  source.addEventListener('update', e => applyUpdate(JSON.parse(e.data)));
  source.onerror = () => {
    document.getElementById('bus-dot').classList.remove('on');
    document.getElementById('bus-text').textContent = 'the dashboard server is not answering (retrying)';
  };
}

connect();
