// Weight specs (engine/…/weights.h forms): magnitude on a frequency grid, and the editor with its
// live magnitude plot whose corner (cutoff) and gain can be dragged.
import { linePlot } from './plot.js';

const c = (re, im = 0) => ({ re, im });
const mul = (a, b) => c(a.re * b.re - a.im * b.im, a.re * b.im + a.im * b.re);
const div = (a, b) => { const d = b.re * b.re + b.im * b.im; return c((a.re * b.re + a.im * b.im) / d, (a.im * b.re - a.re * b.im) / d); };
const add = (a, b) => c(a.re + b.re, a.im + b.im);
const abs = (a) => Math.hypot(a.re, a.im);
const poly = (coef, x) => coef.reduce((acc, k) => add(mul(acc, x), c(k)), c(0));

/**
 * The s at which a continuous prototype is evaluated at frequency w (rad/s): jw when continuous
 * (ts = 0); otherwise the engine's Tustin discretisation evaluated on the unit circle, which is
 * the prototype at s = c (z - 1)/(z + 1), z = e^{jwT}: s = j c tan(wT/2), c = wp/tan(wp T/2)
 * prewarped at wp, or 2/T when wp = 0.
 */
function tustinS(w, ts, prewarp = 0) {
  if (!(ts > 0)) return c(0, w);
  const k = prewarp > 0 ? prewarp / Math.tan((prewarp * ts) / 2) : 2 / ts;
  return c(0, k * Math.tan((w * ts) / 2));
}

/**
 * W at one frequency w (rad/s), as the engine builds it at sample time ts (s; a spec's own
 * sample_time wins): discrete kinds at z = e^{jwT}, continuous kinds Tustin-discretised
 * (prewarped at their corner or notch frequency) when ts > 0, at s = jw when ts = 0.
 */
export function weightAt(spec, w, ts) {
  if (spec.sample_time !== undefined) ts = spec.sample_time;
  const z = c(Math.cos(w * ts), Math.sin(w * ts));
  const inv = (v) => (spec.inverse ? div(c(1), v) : v);
  const k = spec.gain ?? 1;
  switch (spec.type) {
    case 'constant': return c(k);
    case 'integrator': return div(z, add(z, c(-1)));
    case 'double_integrator': { const d = add(z, c(-1)); return div(c(1), mul(d, d)); }
    case 'lowpass1': {
      const wc = spec.cutoff_rad_s;
      return inv(div(c(k * wc), add(tustinS(w, ts, wc), c(wc))));
    }
    case 'lowpass2': {
      const wc = spec.cutoff_rad_s, zeta = spec.damping ?? 0.7;
      return inv(div(c(k * wc * wc), poly([1, 2 * zeta * wc, wc * wc], tustinS(w, ts, wc))));
    }
    case 'notch': {  // the elastic-joint paper's eq. (24)-(25); |W(jw0)| = 1/eps_max at w0 = sqrt(w1 w2)
      const w1 = spec.omega_min_rad_s, w2 = spec.omega_max_rad_s, eb = spec.eps_bar, em = spec.eps_max;
      const alpha = ((w2 - w1) / eb) * Math.sqrt((1 - eb * eb) / (1 - em * em));
      const s = tustinS(w, ts, Math.sqrt(w1 * w2));
      return div(poly([1, alpha, w1 * w2], s), poly([1, em * alpha, w1 * w2], s));
    }
    case 'product': return (spec.factors || []).reduce((acc, f) => mul(acc, weightAt(f, w, ts)), c(1));
    case 'tf': {
      const x = (spec.domain ?? (ts > 0 ? 'z' : 's')) === 's' ? tustinS(w, ts) : z;
      return div(poly(spec.num || [1], x), poly(spec.den || [1], x));
    }
    default: return c(1);
  }
}

export const weightDb = (spec, freqs, ts) => Array.from(freqs, (w) => 20 * Math.log10(abs(weightAt(spec, w, ts))));

export const logGrid = (lo, hi, n = 200) => Array.from({ length: n }, (_, i) => lo * (hi / lo) ** (i / (n - 1)));

const PARAMS = {
  constant: [['gain', '', 1]],
  integrator: [],
  double_integrator: [],
  lowpass1: [['cutoff_rad_s', 'rad/s', 100], ['gain', '', 1], ['inverse', 'bool', false]],
  lowpass2: [['cutoff_rad_s', 'rad/s', 100], ['damping', '', 0.7], ['gain', '', 1], ['inverse', 'bool', false]],
  notch: [['omega_min_rad_s', 'rad/s', 200], ['omega_max_rad_s', 'rad/s', 400], ['eps_bar', '', 0.5], ['eps_max', '', 0.1]],
};
export const WEIGHT_TYPES = [...Object.keys(PARAMS), 'product'];

/** The first factor a drag acts on: a lowpass (corner and gain) or a constant (gain). */
function draggable(spec) {
  if (spec.type === 'lowpass1' || spec.type === 'lowpass2' || spec.type === 'constant') return spec;
  if (spec.type === 'product') for (const f of spec.factors || []) { const d = draggable(f); if (d) return d; }
  return null;
}

let uid = 0;
/**
 * A weight editor: type select, parameter fields (units shown), live magnitude plot. `path` is the
 * spec's JSON pointer of this weight (fields get data-pointer for API error messages).
 * onChange(spec, phase) with phase 'edit' | 'drag' | 'release'.
 */
export function weightEditor({ spec, path, label, ts, range, onChange }) {
  const box = document.createElement('fieldset');
  box.className = 'weight';
  const legendEl = document.createElement('legend');
  legendEl.textContent = label;
  box.append(legendEl);
  const form = document.createElement('div');
  form.className = 'weight-fields';
  const plotEl = document.createElement('div');
  plotEl.className = 'plot weight-plot';
  plotEl.setAttribute('role', 'img');
  plotEl.setAttribute('aria-label', `${label} magnitude`);
  box.append(form, plotEl);
  const freqs = logGrid(range[0], range[1]);
  let plot = null;

  const redraw = () => {
    const y = weightDb(spec, freqs, ts);
    if (!plot) {
      plot = linePlot(plotEl, freqs, { xlabel: 'frequency (rad/s)', ylabel: '|W| (dB)', height: 160,
        series: [{ label: '|W|', y, color: '#1f5fbf', width: 2 }] });
      attachDrag();
    } else plot.setData([freqs, y]);
    plotEl.dataset.magnitude = y.map((v) => v.toFixed(3)).join(',');
  };

  const fields = (s, at, host, depth = 0) => {
    const id = `w${++uid}`;
    const row = document.createElement('div');
    row.className = 'row';
    const lab = document.createElement('label');
    lab.htmlFor = id;
    lab.textContent = depth ? 'factor type' : 'type';
    const sel = document.createElement('select');
    sel.id = id;
    sel.dataset.pointer = `${at}/type`;
    for (const t of WEIGHT_TYPES) sel.append(new Option(t, t, false, t === s.type));
    sel.onchange = () => {
      for (const k of Object.keys(s)) delete s[k];
      s.type = sel.value;
      if (s.type === 'product') s.factors = [{ type: 'lowpass1', cutoff_rad_s: 100 }];
      for (const [name, , def] of PARAMS[s.type] || []) if (name !== 'inverse') s[name] = def;
      rebuild(); changed('edit');
    };
    row.append(lab, sel);
    host.append(row);
    if (s.type === 'product') {
      (s.factors || []).forEach((f, i) => {
        const sub = document.createElement('div');
        sub.className = 'factor';
        fields(f, `${at}/factors/${i}`, sub, depth + 1);
        host.append(sub);
      });
      return;
    }
    for (const [name, unit, def] of PARAMS[s.type] || []) {
      const fid = `w${++uid}`;
      const r = document.createElement('div');
      r.className = 'row';
      const l = document.createElement('label');
      l.htmlFor = fid;
      l.textContent = unit && unit !== 'bool' ? `${name} (${unit})` : name;
      const input = document.createElement('input');
      input.id = fid;
      input.dataset.pointer = `${at}/${name}`;
      if (unit === 'bool') {
        input.type = 'checkbox';
        input.checked = !!s[name];
        input.onchange = () => { s[name] = input.checked; changed('edit'); };
      } else {
        input.type = 'number';
        input.step = 'any';
        input.value = s[name] ?? def;
        input.oninput = () => { if (input.value !== '') { s[name] = Number(input.value); changed('edit'); } };
      }
      r.append(l, input);
      host.append(r);
    }
  };
  const rebuild = () => { form.replaceChildren(); fields(spec, path, form); };
  const changed = (phase) => { redraw(); onChange?.(spec, phase); };
  const syncInputs = () => {
    for (const input of form.querySelectorAll('input[type=number]')) {
      const keys = input.dataset.pointer.slice(path.length).split('/').filter(Boolean);
      let v = spec;
      for (const k of keys) v = v?.[k];
      if (typeof v === 'number') input.value = Number(v.toPrecision(5));
    }
  };

  // Drag on the plot: horizontal moves the corner frequency, vertical the gain (of the first
  // lowpass or constant factor).
  function attachDrag() {
    const over = plot.over;
    over.style.cursor = 'grab';
    let start = null;
    over.addEventListener('pointerdown', (e) => {
      const target = draggable(spec);
      if (!target) return;
      e.preventDefault();
      e.stopPropagation();
      over.setPointerCapture(e.pointerId);
      // The y scale re-ranges as the curve moves: the dB per pixel is taken once, at the press.
      const dbPerPx = (plot.posToVal(0, 'y') - plot.posToVal(over.clientHeight, 'y')) / over.clientHeight;
      const x0 = plot.posToVal(e.clientX - over.getBoundingClientRect().left, 'x');
      start = { target, clientY: e.clientY, gain: target.gain ?? 1, cutoff: target.cutoff_rad_s, x0, dbPerPx };
    }, true);
    over.addEventListener('pointermove', (e) => {
      if (!start) return;
      const r = over.getBoundingClientRect();
      const x = e.clientX - r.left;  // the log frequency scale stays fixed
      const t = start.target;
      // The corner moves by the frequency ratio under the pointer since the press.
      if (start.cutoff !== undefined) t.cutoff_rad_s = Number((start.cutoff * (plot.posToVal(x, 'x') / start.x0)).toPrecision(5));
      // Vertical motion from the press in page pixels: the plot may move on the page meanwhile.
      const ddb = (start.clientY - e.clientY) * start.dbPerPx;
      const sign = t.inverse ? -1 : 1;
      t.gain = Number((start.gain * 10 ** ((sign * ddb) / 20)).toPrecision(5));
      syncInputs();
      changed('drag');
    });
    const end = () => { if (start) { start = null; onChange?.(spec, 'release'); } };
    over.addEventListener('pointerup', end);
    over.addEventListener('pointercancel', end);
  }

  rebuild();
  requestAnimationFrame(redraw);
  return { element: box, refresh: () => { rebuild(); redraw(); } };
}
