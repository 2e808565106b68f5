// REST + WebSocket client of the fdtune server (/api/v1). Errors are ApiError with the
// problem+json field pointer; the access cookie (if any) is sent by the browser itself.
const BASE = '/api/v1';

export class ApiError extends Error {
  constructor(problem, status) {
    super(problem.detail || problem.title || `HTTP ${status}`);
    this.status = status;
    this.field = problem.field || null;
    this.problem = problem;
  }
}

async function parse(res) {
  const type = res.headers.get('content-type') || '';
  if (!res.ok) {
    let problem = { title: res.statusText };
    if (type.includes('json')) problem = await res.json();
    throw new ApiError(problem, res.status);
  }
  if (res.status === 204) return null;
  if (type.includes('json')) return res.json();
  if (type.includes('octet-stream')) return res.arrayBuffer();
  return res.text();
}

export async function request(method, path, body, contentType = 'application/json') {
  const init = { method, headers: {}, credentials: 'same-origin' };
  if (body !== undefined) {
    init.headers['Content-Type'] = contentType;
    init.body = typeof body === 'string' || body instanceof Blob ? body : JSON.stringify(body);
  }
  return parse(await fetch(BASE + path, init));
}

export const get = (path) => request('GET', path);
export const post = (path, body) => request('POST', path, body);
export const put = (path, body) => request('PUT', path, body);
export const del = (path) => request('DELETE', path);
export const href = (path) => BASE + path;

/** Uploads an FRF file; the content type follows the file name (.json, .csv, .mat). */
export function uploadFrf(file) {
  const name = file.name.toLowerCase();
  const type = name.endsWith('.csv') ? 'text/csv' : name.endsWith('.mat') ? 'application/x-matlab-data' : 'application/json';
  const display = encodeURIComponent(file.name.replace(/\.[^.]+$/, ''));
  return request('POST', `/frfs?name=${display}`, file, type);
}

/** Decodes the float32 Bode buffer (?format=float32) into the JSON payload's shape. */
export function decodeBode(buffer) {
  const view = new DataView(buffer);
  const headerLength = view.getUint32(0, true);
  const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buffer, 4, headerLength)));
  const data = new Float32Array(buffer, 4 + headerLength, header.byte_length / 4);
  const nf = header.frequency_count;
  let at = 0;
  const take = () => { const a = data.subarray(at, at + nf); at += nf; return a; };
  const frequency = take();
  const arrays = header.per_point_arrays;
  const channels = header.channels.map((c) => {
    const out = { input: c.input, output: c.output, magnitude_db: [], phase_deg: [] };
    if (header.has_variance) out.variance_db = [];
    for (let p = 0; p < header.points.length; ++p) for (const name of arrays) out[name].push(take());
    return out;
  });
  return { kind: 'bode', unit: header.unit, frequency, points: header.points, has_variance: header.has_variance, channels };
}

async function bodeAt(path, unit) {
  const res = await fetch(href(`${path}${path.includes('?') ? '&' : '?'}unit=${encodeURIComponent(unit)}&format=float32`));
  const buffer = await parse(res);
  const received = performance.now();
  const data = decodeBode(buffer);
  return Object.assign(data, { received, decoded: performance.now() });
}

/** The Bode payload of an FRF set; `received` and `decoded` are performance.now() times (ms). */
export const bode = (frf, unit) => bodeAt(`/frfs/${encodeURIComponent(frf)}/bode`, unit);

/** The Bode payload of a design's loop gain G K (of = 'loop') or controller K ('controller'). */
export const designBode = (design, of, unit) => bodeAt(`/designs/${encodeURIComponent(design)}/bode?of=${of}`, unit);

/** The event stream: one WebSocket, re-opened when lost; handlers per event type. */
class Stream {
  constructor() {
    this.handlers = new Map();
    this.topics = new Set(['jobs', 'resources']);
    this.queue = [];
    this.request = 0;
    this.open();
  }
  open() {
    const url = `${location.protocol === 'https:' ? 'wss' : 'ws'}://${location.host}${BASE}/stream`;
    this.ws = new WebSocket(url);
    this.ws.onopen = () => {
      this.ws.send(JSON.stringify({ type: 'subscribe', topics: [...this.topics] }));
      for (const m of this.queue.splice(0)) this.ws.send(m);
    };
    this.ws.onmessage = (e) => {
      const msg = JSON.parse(e.data);
      for (const h of this.handlers.get(msg.type) || []) h(msg);
      for (const h of this.handlers.get('*') || []) h(msg);
    };
    this.ws.onclose = () => { this.retry = setTimeout(() => this.open(), 1000); };
  }
  send(msg) {
    msg.request = ++this.request;
    const text = JSON.stringify(msg);
    if (this.ws.readyState === WebSocket.OPEN) this.ws.send(text); else this.queue.push(text);
    return msg.request;
  }
  subscribe(topic) {
    if (this.topics.has(topic)) return;
    this.topics.add(topic);
    this.send({ type: 'subscribe', topics: [topic] });
  }
  /** Registers a handler for events of one type ('*' = all); returns a function removing it. */
  on(type, fn) {
    if (!this.handlers.has(type)) this.handlers.set(type, new Set());
    this.handlers.get(type).add(fn);
    return () => this.handlers.get(type).delete(fn);
  }
}

let stream = null;
export function events() { return stream || (stream = new Stream()); }

/** Resolves with the final job record when the job leaves queued/running; onProgress(record). */
export function waitJob(job, onProgress = () => {}) {
  const s = events();
  s.subscribe(`job:${job.id}`);
  return new Promise((resolve) => {
    const done = (rec) => ['succeeded', 'failed', 'cancelled'].includes(rec.state);
    const offs = [];
    const finish = (rec) => { offs.forEach((f) => f()); resolve(rec); };
    offs.push(s.on('job', (m) => { if (m.job.id === job.id) { onProgress(m.job); if (done(m.job)) finish(m.job); } }));
    offs.push(s.on('progress', (m) => { if (m.job === job.id) onProgress({ ...job, progress: m.progress, stage: m.stage, state: 'running' }); }));
    // The job may have finished before the subscription took effect.
    get(`/jobs/${job.id}`).then((rec) => { if (done(rec)) finish(rec); }).catch(() => {});
  });
}
