// Workspace: FRF sets, specs, designs, runs and jobs; live job state from the stream; delete, download.
import { get, del, href, events } from '../api.js';
import { h, fmt } from '../ui.js';

const KINDS = [
  { key: 'frfs', title: 'FRF sets', open: (r) => `#/frf/${r.id}`, downloads: (r) => [['JSON', `/frfs/${r.id}?format=json`], ['CSV', `/frfs/${r.id}?format=csv`], ['MAT', `/frfs/${r.id}?format=mat`]],
    cols: [['points', (r) => (r.operating_points || []).length], ['size', (r) => `${(r.outputs || []).length}×${(r.inputs || []).length}`], ['frequencies', (r) => r.frequencies]] },
  { key: 'specs', title: 'Design specs', open: (r) => `#/design/${r.id}`, downloads: (r) => [['JSON', `/specs/${r.id}`]], cols: [] },
  { key: 'designs', title: 'Designs', open: (r) => `#/result/${r.id}`, downloads: (r) => [['JSON', `/designs/${r.id}`], ['C header', `/designs/${r.id}/header`]],
    cols: [['status', (r) => r.status], ['objective', (r) => fmt(r.objective)]] },
  { key: 'runs', title: 'Simulation runs', open: (r) => `#/simulate?run=${r.id}`, downloads: (r) => [['JSON', `/runs/${r.id}`]], cols: [] },
];

export async function render(root) {
  root.append(h('h2', {}, 'Workspace'));
  const sections = h('div');
  const jobs = h('section', { 'aria-labelledby': 'jobs-h' });
  root.append(sections, jobs);

  const load = async () => {
    const lists = await Promise.all(KINDS.map((k) => get(`/${k.key}`)));
    sections.replaceChildren(...KINDS.map((k, i) => table(k, lists[i], load)));
  };
  const rows = new Map();
  const jobRow = (j) => {
    const cancel = h('button', { onclick: () => del(`/jobs/${j.id}`).catch(() => {}), 'aria-label': `cancel job ${j.name || j.id}` }, 'Cancel');
    const row = h('tr', { dataset: { job: j.id } },
      h('td', {}, j.name || j.id), h('td', {}, j.kind),
      h('td', { class: `state-${j.state}` }, j.state), h('td', {}, h('progress', { max: 1, value: j.progress || 0, 'aria-label': `progress of ${j.name || j.id}` })),
      h('td', {}, j.stage || j.error || ''), h('td', {}, ['queued', 'running'].includes(j.state) ? cancel : resultLinks(j)));
    return row;
  };
  const jobsBody = h('tbody');
  jobs.append(h('h3', { id: 'jobs-h' }, 'Jobs'), h('table', { 'aria-label': 'Jobs' },
    h('thead', {}, h('tr', {}, ...['name', 'kind', 'state', 'progress', 'stage', ''].map((t) => h('th', {}, t)))), jobsBody));
  const loadJobs = async () => {
    const list = (await get('/jobs')).items.sort((a, b) => String(b.created).localeCompare(String(a.created)));
    rows.clear();
    jobsBody.replaceChildren(...list.slice(0, 30).map((j) => { const r = jobRow(j); rows.set(j.id, r); return r; }));
  };
  await Promise.all([load(), loadJobs()]);

  const s = events();
  const offs = [
    s.on('job', (m) => {
      const old = rows.get(m.job.id);
      const row = jobRow(m.job);
      rows.set(m.job.id, row);
      if (old) old.replaceWith(row); else jobsBody.prepend(row);
    }),
    s.on('progress', (m) => {
      const row = rows.get(m.job);
      if (!row) return;
      row.querySelector('progress').value = m.progress;
      row.children[4].textContent = m.stage || '';
    }),
    s.on('resource', () => { load().catch(() => {}); }),
  ];
  return () => offs.forEach((f) => f());
}

function resultLinks(j) {
  const r = j.result || {};
  const out = [];
  if (r.frf) out.push(h('a', { href: `#/frf/${r.frf}` }, 'FRF'));
  if (r.design) out.push(h('a', { href: `#/result/${r.design}` }, 'design'));
  if (r.run) out.push(h('a', { href: `#/simulate?run=${r.run}` }, 'run'));
  return h('span', {}, ...out.flatMap((a, i) => (i ? [' ', a] : [a])));
}

function table(kind, list, reload) {
  const body = h('tbody');
  for (const r of list.items) {
    const remove = h('button', {
      'aria-label': `delete ${r.name || r.id}`,
      onclick: async (e) => {
        try { await del(`/${kind.key}/${r.id}`); await reload(); } catch (err) {
          e.target.after(h('span', { class: 'field-error', role: 'alert' }, ` ${err.message}`));
        }
      },
    }, 'Delete');
    body.append(h('tr', { dataset: { id: r.id } },
      h('td', {}, h('a', { href: kind.open(r) }, r.name || r.id)),
      h('td', {}, String(r.created || '').replace('T', ' ').replace(/\..*$/, '')),
      ...kind.cols.map(([, f]) => h('td', {}, String(f(r) ?? ''))),
      h('td', {}, ...kind.downloads(r).flatMap(([l, p]) => [h('a', { href: href(p), download: '' }, l), ' '])),
      h('td', {}, remove)));
  }
  for (const d of list.damaged || []) body.append(h('tr', { class: 'error' }, h('td', { colspan: 5 }, `damaged: ${d.file}: ${d.reason}`)));
  return h('section', {}, h('h3', {}, kind.title), list.items.length || (list.damaged || []).length
    ? h('table', { 'aria-label': kind.title }, h('thead', {}, h('tr', {}, ...['name', 'created', ...kind.cols.map(([c]) => c), 'download', ''].map((t) => h('th', {}, t)))), body)
    : h('p', {}, 'none'));
}
