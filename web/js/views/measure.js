// Measure view: the operating grid on the {r, h} plane (click adds, drag moves, Delete removes),
// then a measure job on the simulated cylindrical arm with a progress bar; the new FRF set opens.
import { post, waitJob } from '../api.js';
import { setQuery } from '../app.js';
import { h, field, showError, jobProgress, clearErrors } from '../ui.js';

const R = [0.2, 0.6], H = [0.0, 0.6];  // plane shown (m)
const W = 420, HT = 320, PAD = 40;
const sx = (r) => PAD + ((r - R[0]) / (R[1] - R[0])) * (W - 2 * PAD);
const sy = (z) => HT - PAD - ((z - H[0]) / (H[1] - H[0])) * (HT - 2 * PAD);
const round = (v) => Math.round(v * 1000) / 1000;

export async function render(root, args, query) {
  root.append(h('h2', {}, 'Measure an FRF set on the simulated cylindrical arm'));
  let points = [];
  try { points = JSON.parse(query.get('grid') || 'null'); } catch { points = null; }
  if (!Array.isArray(points)) points = [{ r_m: 0.3, h_m: 0.3 }, { r_m: 0.45, h_m: 0.3 }];
  let selected = -1;
  const svgNS = 'http://www.w3.org/2000/svg';
  const svg = document.createElementNS(svgNS, 'svg');
  svg.setAttribute('class', 'opgrid');
  svg.setAttribute('width', W);
  svg.setAttribute('height', HT);
  svg.setAttribute('role', 'application');
  svg.setAttribute('aria-label', 'operating grid: r (m) horizontal, h (m) vertical; click to add a point');
  const table = h('tbody');
  const save = () => setQuery({ grid: JSON.stringify(points) });

  const draw = () => {
    svg.replaceChildren();
    const el = (tag, attrs, text) => { const e = document.createElementNS(svgNS, tag); for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v); if (text) e.textContent = text; svg.append(e); return e; };
    for (let r = R[0]; r <= R[1] + 1e-9; r += 0.1) { el('line', { x1: sx(r), x2: sx(r), y1: sy(H[0]), y2: sy(H[1]), stroke: '#eee' }); el('text', { x: sx(r) - 10, y: HT - PAD + 16, 'font-size': 11 }, r.toFixed(1)); }
    for (let z = H[0]; z <= H[1] + 1e-9; z += 0.1) { el('line', { x1: sx(R[0]), x2: sx(R[1]), y1: sy(z), y2: sy(z), stroke: '#eee' }); el('text', { x: 8, y: sy(z) + 4, 'font-size': 11 }, z.toFixed(1)); }
    el('text', { x: W / 2 - 20, y: HT - 6, 'font-size': 12 }, 'r (m)');
    el('text', { x: 4, y: 16, 'font-size': 12 }, 'h (m)');
    points.forEach((p, i) => {
      const c = el('circle', { cx: sx(p.r_m), cy: sy(p.h_m), r: 7, class: i === selected ? 'selected' : '', 'data-index': i, tabindex: 0, role: 'button', 'aria-label': `point ${i + 1}: r ${p.r_m} m, h ${p.h_m} m` });
      c.addEventListener('keydown', (e) => {
        const step = 0.01;
        if (e.key === 'Delete' || e.key === 'Backspace') { points.splice(i, 1); selected = -1; update(); return; }
        const d = { ArrowLeft: [-step, 0], ArrowRight: [step, 0], ArrowUp: [0, step], ArrowDown: [0, -step] }[e.key];
        if (d) { e.preventDefault(); p.r_m = round(p.r_m + d[0]); p.h_m = round(p.h_m + d[1]); selected = i; update(); svg.querySelector(`[data-index="${i}"]`)?.focus(); }
      });
    });
    table.replaceChildren(...points.map((p, i) => h('tr', {}, h('td', {}, String(i + 1)), h('td', {}, p.r_m.toFixed(3)), h('td', {}, p.h_m.toFixed(3)),
      h('td', {}, h('button', { onclick: () => { points.splice(i, 1); update(); }, 'aria-label': `remove point ${i + 1}` }, 'Remove')))));
  };
  const update = () => { draw(); save(); };
  const toPlane = (e) => {
    const b = svg.getBoundingClientRect();
    const x = e.clientX - b.left, y = e.clientY - b.top;
    return { r_m: round(R[0] + ((x - PAD) / (W - 2 * PAD)) * (R[1] - R[0])), h_m: round(H[0] + ((HT - PAD - y) / (HT - 2 * PAD)) * (H[1] - H[0])) };
  };
  let dragging = -1;
  svg.addEventListener('pointerdown', (e) => {
    const i = e.target.dataset?.index;
    if (i === undefined) return;
    dragging = Number(i); selected = dragging;
    svg.setPointerCapture(e.pointerId);
  });
  svg.addEventListener('pointermove', (e) => {
    if (dragging < 0) return;
    Object.assign(points[dragging], toPlane(e));

    draw();
  });
  svg.addEventListener('pointerup', (e) => {
    if (dragging >= 0) { dragging = -1; save(); return; }
    if (e.target === svg) { points.push(toPlane(e)); selected = points.length - 1; update(); }
  });

  const comp = h('input', { type: 'checkbox' });
  const name = h('input', { type: 'text', value: 'measured grid' });
  const run = h('button', { class: 'primary' }, 'Run measurement');
  const form = h('form', { onsubmit: (e) => { e.preventDefault(); start(); } },
    field('name', name, '/name').row, field('kinematic calibration', comp, '/compensation').row, run);
  const progressHost = h('div');
  root.append(h('div', { class: 'columns' },
    h('div', {}, svg, h('p', {}, 'Click the plane to add a point, drag to move, focus a point and use the arrow keys or Delete.')),
    h('div', {}, h('table', { 'aria-label': 'operating points' }, h('thead', {}, h('tr', {}, ...['#', 'r (m)', 'h (m)', ''].map((t) => h('th', {}, t)))), table),
      form, progressHost)));
  table.dataset.pointer = '/grid';
  draw();

  async function start() {
    clearErrors(root);
    run.disabled = true;
    try {
      const job = await post('/jobs', { kind: 'measure', model: 'cylindrical', name: name.value, compensation: comp.checked,
        grid: points.map((p, i) => ({ name: `p${i + 1}`, r_m: p.r_m, h_m: p.h_m })) });
      const prog = jobProgress(job);
      const cancel = h('button', { onclick: () => fetch(`/api/v1/jobs/${job.id}`, { method: 'DELETE' }) }, 'Cancel');
      progressHost.replaceChildren(prog.element, cancel);
      const done = await waitJob(job, prog.update);
      prog.update(done);
      cancel.remove();
      if (done.state === 'succeeded' && done.result?.frf) location.hash = `#/frf/${done.result.frf}`;
      else progressHost.append(h('p', { class: 'error', role: 'alert' }, done.error || done.state));
    } catch (err) { showError(root, err, progressHost); } finally { run.disabled = false; }
  }
}
