// Web page benchmarks in headless Chromium against a live `fdtune serve`:
//  1. the 15 × 500 × 9 Bode set (15 points, 500 frequencies, 3 × 3 channels, with variances)
//     drawn: from the decoded payload to the frame after the last of the 18 plots (ms);
//  2. drag-to-redraw latency on the demo design: a weight dragged at 20 Hz on its plot; the page
//     keeps one re-tune in flight and sends the newest change when it is answered, so each
//     request carries the moves since the last; latency = the oldest move a request carries →
//     the frame after the σ plots were redrawn with its answer (ms, p50/p95 over the requests).
//   node bench/web/bench.mjs [--fdtune build/bin/fdtune] [--moves 40]
import fs from 'node:fs';
import { startServer, launch } from '../../tests/web/run.mjs';

const arg = (name, def) => { const i = process.argv.indexOf(name); return i > 0 ? process.argv[i + 1] : def; };
const moves = Number(arg('--moves', 40));
const quantile = (a, q) => { const s = [...a].sort((x, y) => x - y); return s[Math.min(s.length - 1, Math.floor(q * s.length))]; };

function bodeSet(points = 15, nf = 500) {
  const f = Array.from({ length: nf }, (_, k) => 1 * 3000 ** (k / (nf - 1)));
  const ops = Array.from({ length: points }, (_, p) => {
    const wr = 300 + 20 * p;
    const re = [], im = [], variance = [];
    for (const w of f) {
      const R = [], I = [], V = [];
      for (let o = 0; o < 3; ++o) {
        const r = [], i = [], v = [];
        for (let u = 0; u < 3; ++u) {
          // G = g / (1 - (w/wr)^2 + j 2ζ w/wr) / (j w / 50 + 1)
          const g = o === u ? 1 : 0.05 * (1 + o + u), x = w / wr, zeta = 0.05;
          const a = 1 - x * x, b = 2 * zeta * x, c = 1, d = w / 50;
          const dre = a * c - b * d, dim = a * d + b * c, den = dre * dre + dim * dim;
          r.push((g * dre) / den); i.push((-g * dim) / den); v.push(1e-6 * (1 + p));
        }
        R.push(r); I.push(i); V.push(v);
      }
      re.push(R); im.push(I); variance.push(V);
    }
    return { name: `p${p + 1}`, scheduling: { r: 0.2 + 0.025 * p }, response: { re, im }, variance };
  });
  return { schema: 'fdtune.frf/1', sample_time: 0.001, frequency_unit: 'rad/s', frequencies: f, inputs: ['u_r', 'u_theta', 'u_h'], outputs: ['r', 'theta', 'h'], operating_points: ops };
}

const server = startServer();
const base = await server.url;
const { context } = await launch();
const page = context.pages()[0] || (await context.newPage());
try {
  const up = await fetch(new URL('api/v1/frfs?name=bench-15x500x9', base), { method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(bodeSet()) });
  const frf = await up.json();
  const draws = [];
  for (let k = 0; k < 5; ++k) {
    await page.goto(`${base}#/frf/${frf.id}?r=${k}`);
    await page.locator('#view[data-ready=true]').waitFor({ timeout: 60_000 });
    draws.push(Number(await page.locator('#view').getAttribute('data-draw-ms')));
  }
  console.log(`bode 15x500x9 draw from data receipt (ms), 5 loads: ${draws.join(' ')}; median ${quantile(draws, 0.5)}`);

  // The demo design (ready seconds after the first start).
  let design = null;
  for (let t = 0; t < 120 && !design; ++t) {
    design = (await (await fetch(new URL('api/v1/designs', base))).json()).items.find((d) => d.name === 'Demo LPV design');
    if (!design) await new Promise((r) => setTimeout(r, 1000));
  }
  await page.goto(`${base}#/result/${design.id}`);
  await page.locator('#view[data-ready=true]').waitFor({ timeout: 60_000 });
  const over = page.getByRole('img', { name: /T_yv bound weight .* magnitude/ }).locator('.u-over');
  const box = await over.boundingBox();
  await page.mouse.move(box.x + box.width * 0.4, box.y + box.height * 0.5);
  await page.mouse.down();
  for (let k = 1; k <= moves; ++k) {
    await page.mouse.move(box.x + box.width * (0.4 + (0.2 * k) / moves), box.y + box.height * 0.5 + (10 * k) / moves);
    await page.waitForTimeout(50);  // 20 Hz pointer moves
  }
  await page.mouse.up();
  await page.waitForFunction(() => { const h = document.getElementById('sigma-plots'); return h.dataset.updated && h.dataset.updated === h.dataset.pending; }, null, { timeout: 120_000 });
  await page.waitForTimeout(200);
  const lat = await page.evaluate(() => {
    const marks = new Map(performance.getEntriesByType('mark').map((m) => [m.name, m.startTime]));
    const out = [];
    for (const [name, t] of marks) if (name.startsWith('retune-drawn-')) { const sent = marks.get(name.replace('drawn', 'sent')); if (sent != null) out.push(t - sent); }
    return out;
  });
  console.log(`drag-to-redraw latency (ms), ${moves} pointer moves at 20 Hz, ${lat.length} re-tunes drawn: p50 ${quantile(lat, 0.5).toFixed(1)}, p95 ${quantile(lat, 0.95).toFixed(1)}`);
} finally {
  await context.close();
  const exited = new Promise((r) => server.child.once('exit', r));
  server.child.kill('SIGINT');
  await exited;
  fs.rmSync(server.workspace, { recursive: true, force: true });
}
