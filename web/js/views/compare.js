// Compare: two designs overlaid on the same σ plots and on the Bode plots of their loop gains
// L = G K (or controllers K) per operating point: solid the first design, dashed the second.
import { get, designBode } from '../api.js';
import { setQuery } from '../app.js';
import { palette, legend } from '../plot.js';
import { drawSigma, sigmaSeries } from './result.js';
import { drawBode } from './frf.js';
import { h, field } from '../ui.js';

const DASH = [5, 4];

export async function render(root, [a, b], query) {
  root.append(h('h2', {}, 'Compare two designs'));
  const designs = (await get('/designs')).items;
  const pick = (value, which) => {
    const s = h('select', {}, h('option', { value: '' }, '—'), ...designs.map((d) => h('option', { value: d.id, selected: d.id === value }, d.name || d.id)));
    s.onchange = () => { const [x, y] = which === 0 ? [s.value, b] : [a, s.value]; location.hash = `#/compare/${x || ''}${y ? `/${y}` : ''}`; };
    return s;
  };
  const of = query.get('of') === 'controller' ? 'controller' : 'loop';
  const ofSel = h('select', {}, h('option', { value: 'loop', selected: of === 'loop' }, 'loop gain L = G K'), h('option', { value: 'controller', selected: of === 'controller' }, 'controller K'));
  ofSel.onchange = () => { setQuery({ of: ofSel.value }); window.dispatchEvent(new HashChangeEvent('hashchange')); };
  root.append(h('div', { class: 'toolbar' }, field('design A (solid)', pick(a, 0)).row, field('design B (dashed)', pick(b, 1)).row, field('Bode of', ofSel).row));
  if (!a || !b) return;
  const [sa, sb, ba, bb] = await Promise.all([get(`/designs/${a}/sigma`), get(`/designs/${b}/sigma`), designBode(a, of, 'rad/s'), designBode(b, of, 'rad/s')]);
  const colors = palette(sa.points.length);
  const readout = h('div', { class: 'readout' });
  const host = h('div', { class: 'grid-2', id: 'compare-plots' });
  host.readout = readout;
  const bodeHost = h('div', { class: 'grid-2', id: 'compare-bode' });
  const nameOf = (id) => designs.find((d) => d.id === id)?.name || id;
  root.append(legend([...sa.points.map((p, i) => ({ label: p.name, color: colors[i] })), { label: `A: ${nameOf(a)}`, color: 'dimgray' }, { label: `B: ${nameOf(b)}`, color: 'dimgray', dash: true }]), readout,
    h('h3', {}, 'Singular values'), host, h('h3', {}, of === 'loop' ? 'Loop gain L = G K per operating point' : 'Controller K per operating point'), bodeHost);
  const sameGrid = sa.frequency.length === sb.frequency.length && sa.points.length === sb.points.length;
  drawSigma(host, sa, colors, (ch) => {
    const other = sb.channels.find((c) => c.channel === ch.channel);
    return other && sameGrid ? sigmaSeries(other, sb.points, colors, { dash: DASH, suffix: ' (B)' }) : [];
  });
  // B's channel with A's input and output names, on the same grid and points, else A alone.
  const sameBode = ba.frequency.length === bb.frequency.length && ba.points.length === bb.points.length;
  const partner = (ch) => (sameBode ? bb.channels.find((c) => c.input === ch.input && c.output === ch.output) : null);
  drawBode(bodeHost, ba, { unit: 'rad/s', band: false, colors, readout, sync: 'sigma', extra: (ch, kind) => {
    const other = partner(ch);
    if (!other) return [];
    const arrays = kind === 'magnitude' ? other.magnitude_db : other.phase_deg;
    return arrays.map((y, p) => ({ label: `${bb.points[p].name} (B)`, y, color: colors[p], dash: DASH }));
  } });
  if (!sameGrid || !sameBode) root.append(h('p', {}, 'The designs were analysed on different frequency grids or points; only A is drawn.'));
}
