// Compare: two designs overlaid on the same σ plots (solid: first, dashed: second) and the Bode
// plots of their FRF sets.
import { get } from '../api.js';
import { palette, legend } from '../plot.js';
import { drawSigma, sigmaSeries } from './result.js';
import { h, field } from '../ui.js';

export async function render(root, [a, b]) {
  root.append(h('h2', {}, 'Compare two designs'));
  const designs = (await get('/designs')).items;
  const pick = (value, which) => {
    const s = h('select', {}, h('option', { value: '' }, '—'), ...designs.map((d) => h('option', { value: d.id, selected: d.id === value }, d.name || d.id)));
    s.onchange = () => { const [x, y] = which === 0 ? [s.value, b] : [a, s.value]; location.hash = `#/compare/${x || ''}${y ? `/${y}` : ''}`; };
    return s;
  };
  root.append(h('div', { class: 'toolbar' }, field('design A (solid)', pick(a, 0)).row, field('design B (dashed)', pick(b, 1)).row));
  if (!a || !b) return;
  const [sa, sb] = await Promise.all([get(`/designs/${a}/sigma`), get(`/designs/${b}/sigma`)]);
  const colors = palette(sa.points.length);
  const readout = h('div', { class: 'readout' });
  const host = h('div', { class: 'grid-2', id: 'compare-plots' });
  host.readout = readout;
  const nameOf = (id) => designs.find((d) => d.id === id)?.name || id;
  root.append(legend([...sa.points.map((p, i) => ({ label: p.name, color: colors[i] })), { label: `A: ${nameOf(a)}`, color: 'dimgray' }, { label: `B: ${nameOf(b)}`, color: 'dimgray', dash: true }]), readout, host);
  const sameGrid = sa.frequency.length === sb.frequency.length;
  drawSigma(host, sa, colors, (ch) => {
    const other = sb.channels.find((c) => c.channel === ch.channel);
    return other && sameGrid && other.points.length === sa.points.length ? sigmaSeries(other, sb.points, colors, { dash: [5, 4], suffix: ' (B)' }) : [];
  });
  if (!sameGrid) root.append(h('p', {}, 'The designs were analysed on different frequency grids; only A is drawn.'));
}
