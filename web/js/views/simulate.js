// Simulation view: Hilbert runs of chosen designs on the simulated arm; the path in tool space
// (desired and actual), δ(t), and a Table-1-style comparison of the stored runs (δ's L2 norm,
// normalised by the largest).
import { get, post, waitJob } from '../api.js';
import { setQuery } from '../app.js';
import { linePlot, palette, legend } from '../plot.js';
import { h, field, showError, clearErrors, jobProgress, fmt } from '../ui.js';

export async function render(root, args, query) {
  root.append(h('h2', {}, 'Simulation: the Hilbert benchmark on the cylindrical arm'));
  const [designs, runs] = await Promise.all([get('/designs'), get('/runs')]);
  const chosen = new Set((query.get('design') || '').split(',').filter(Boolean));
  const boxes = designs.items.map((d) => {
    const c = h('input', { type: 'checkbox', checked: chosen.has(d.id), value: d.id });
    return field(`${d.name || d.id} (${d.status})`, c).row;
  });
  const order = h('input', { type: 'number', value: 1, min: 1, max: 4, step: 1 });
  const speed = h('input', { type: 'number', value: 0.1, step: 'any' });
  const comp = h('input', { type: 'checkbox' });
  const go = h('button', { class: 'primary' }, 'Run simulation');
  const progress = h('div');
  const form = h('form', { onsubmit: (e) => { e.preventDefault(); start(); } }, h('fieldset', {}, h('legend', {}, 'designs'), ...boxes),
    field('Hilbert order', order, '/hilbert_order').row, field('max speed (m/s)', speed, '/max_speed').row, field('kinematic compensation', comp, '/compensation').row, go, progress);
  const table = runTable(runs.items, designs.items);
  const traces = h('div');
  root.append(h('div', { class: 'columns' }, h('div', {}, form, h('h3', {}, 'Comparison'), table), traces));
  const runIds = (query.get('run') || '').split(',').filter(Boolean);
  if (runIds.length) await showRuns(traces, runIds, runs.items, designs.items);

  async function start() {
    clearErrors(root);
    const ids = [...form.querySelectorAll('fieldset input:checked')].map((c) => c.value);
    go.disabled = true;
    progress.replaceChildren();
    try {
      const params = { hilbert_order: Number(order.value), max_speed: Number(speed.value), compensation: comp.checked };
      const jobs = ids.length ? await Promise.all(ids.map((d) => post('/jobs', { kind: 'simulate', controller: 'design', design: d, ...params })))
        : [await post('/jobs', { kind: 'simulate', controller: 'open-loop', ...params })];
      const done = await Promise.all(jobs.map((j) => { const p = jobProgress(j); progress.append(p.element); return waitJob(j, p.update).then((r) => { p.update(r); return r; }); }));
      const made = done.filter((j) => j.result?.run).map((j) => j.result.run);
      setQuery({ design: ids.join(','), run: made.join(',') });
      window.dispatchEvent(new HashChangeEvent('hashchange'));
    } catch (err) { showError(form, err, progress); } finally { go.disabled = false; }
  }
}

function runTable(runs, designs) {
  const l2 = runs.map((r) => r.deviation?.l2_m ?? null);
  const ref = Math.max(...l2.filter((v) => v != null), 0) || 1;
  const name = (r) => designs.find((d) => d.id === r.design)?.name || r.design || 'open loop / PID';
  return h('table', { 'aria-label': 'simulation comparison' }, h('thead', {}, h('tr', {}, ...['run', 'controller', '‖δ‖₂ (m)', 'normalised', 'rms δ (m)', 'max δ (m)'].map((t) => h('th', {}, t)))),
    h('tbody', {}, runs.map((r, i) => h('tr', {}, h('td', {}, h('a', { href: `#/simulate?run=${r.id}` }, r.name || r.id)), h('td', {}, name(r)),
      h('td', {}, fmt(l2[i])), h('td', {}, l2[i] == null ? '–' : fmt(l2[i] / ref, 3)), h('td', {}, fmt(r.deviation?.rms_m)), h('td', {}, fmt(r.deviation?.max_m))))));
}

async function showRuns(host, ids, runs, designs) {
  const traces = await Promise.all(ids.map((id) => get(`/runs/${id}/trace?max_points=2000`)));
  const colors = palette(ids.length + 1);
  const label = (id) => { const r = runs.find((x) => x.id === id); return designs.find((d) => d.id === r?.design)?.name || r?.name || id; };
  const sig = (t, n) => t.signals.find((s) => s.name === n);
  // Path in tool space: x = r cos θ, y = r sin θ (top view), desired and actual.
  const svgNS = 'http://www.w3.org/2000/svg';
  const svg = document.createElementNS(svgNS, 'svg');
  svg.setAttribute('width', 420); svg.setAttribute('height', 420); svg.setAttribute('class', 'opgrid');
  svg.setAttribute('role', 'img'); svg.setAttribute('aria-label', 'path in tool space, desired and actual');
  const paths = [];
  const xy = (t, rn, thn) => { const r = sig(t, rn), th = sig(t, thn); const n = Math.min(r.value.length, th.value.length); return Array.from({ length: n }, (_, k) => [r.value[k] * Math.cos(th.value[k]), r.value[k] * Math.sin(th.value[k])]); };
  paths.push({ pts: xy(traces[0], 'r_ref', 'theta_ref'), color: 'black', dash: '5 4', label: 'desired' });
  traces.forEach((t, i) => paths.push({ pts: xy(t, 'r', 'theta'), color: colors[i], label: label(ids[i]) }));
  const all = paths.flatMap((p) => p.pts);
  const [x0, x1] = [Math.min(...all.map((p) => p[0])), Math.max(...all.map((p) => p[0]))];
  const [y0, y1] = [Math.min(...all.map((p) => p[1])), Math.max(...all.map((p) => p[1]))];
  const sc = 380 / Math.max(x1 - x0, y1 - y0, 1e-9);
  for (const p of paths) {
    const pl = document.createElementNS(svgNS, 'polyline');
    pl.setAttribute('points', p.pts.map(([x, y]) => `${(20 + (x - x0) * sc).toFixed(1)},${(400 - (y - y0) * sc).toFixed(1)}`).join(' '));
    pl.setAttribute('fill', 'none'); pl.setAttribute('stroke', p.color); pl.setAttribute('stroke-width', 1.2);
    if (p.dash) pl.setAttribute('stroke-dasharray', p.dash);
    svg.append(pl);
  }
  const dEl = h('div', { class: 'plot', role: 'img', 'aria-label': 'deviation over time' });
  host.append(h('h3', {}, 'Path in tool space (top view, x = r cos θ, y = r sin θ, m)'), legend(paths.map((p) => ({ label: p.label, color: p.color, dash: !!p.dash }))), svg,
    h('h3', {}, 'Deviation δ(t)'), dEl);
  const d0 = sig(traces[0], 'deviation');
  linePlot(dEl, d0.time_s, { xlabel: 'time (s)', ylabel: 'δ (m)', logX: false, series: traces.map((t, i) => ({ label: label(ids[i]), y: resample(sig(t, 'deviation'), d0.time_s), color: colors[i] })) });
}

/** A signal on another time grid (linear interpolation), for plots sharing one x array. */
function resample(s, t) {
  if (s.time_s === t || s.time_s.length === t.length) return s.value;
  let j = 0;
  return t.map((x) => { while (j + 1 < s.time_s.length - 1 && s.time_s[j + 1] < x) ++j; const a = s.time_s[j], b = s.time_s[j + 1] ?? a; const w = b > a ? (x - a) / (b - a) : 0; return s.value[j] + w * ((s.value[j + 1] ?? s.value[j]) - s.value[j]); });
}
