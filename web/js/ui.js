// Small DOM helpers shared by the views: element builder, API error display next to fields.
export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v == null || v === false) continue;
    if (k.startsWith('on')) el.addEventListener(k.slice(2), v);
    else if (k === 'dataset') Object.assign(el.dataset, v);
    else if (k in el && typeof v !== 'string') el[k] = v;
    else el.setAttribute(k, v === true ? '' : v);
  }
  for (const c of children.flat()) if (c != null && c !== false) el.append(c instanceof Node ? c : String(c));
  return el;
}

let uid = 0;
/** A labelled field row: returns {row, input}; `pointer` is the JSON pointer API errors name. */
export function field(label, input, pointer) {
  input.id ||= `f${++uid}`;
  if (pointer) input.dataset.pointer = pointer;
  const row = h('div', { class: 'row' }, h('label', { for: input.id }, label), input);
  return { row, input };
}

export function clearErrors(root) {
  for (const e of root.querySelectorAll('.field-error')) e.remove();
  for (const e of root.querySelectorAll('.invalid')) { e.classList.remove('invalid'); e.removeAttribute('aria-invalid'); }
}

/**
 * Shows an ApiError next to the field its pointer names (the longest matching data-pointer
 * prefix), or in `fallback`. Returns the element showing it.
 */
export function showError(root, err, fallback) {
  clearErrors(root);
  const pointer = err.field || '';
  let target = null;
  if (pointer) {
    let best = -1;
    for (const el of root.querySelectorAll('[data-pointer]')) {
      const p = el.dataset.pointer;
      if ((pointer === p || pointer.startsWith(`${p}/`)) && p.length > best) { best = p.length; target = el; }
    }
  }
  const msg = h('div', { class: 'field-error', role: 'alert' }, err.message);
  if (target) {
    target.classList.add('invalid');
    target.setAttribute('aria-invalid', 'true');
    msg.id = `${target.id}-error`;
    target.setAttribute('aria-describedby', msg.id);
    (target.closest('.row') || target).after(msg);
    target.focus();
    // The message stands until the field is edited.
    target.addEventListener('input', () => { msg.remove(); target.classList.remove('invalid'); target.removeAttribute('aria-invalid'); }, { once: true });
  } else (fallback || root).append(msg);
  return msg;
}

export function download(href, label) {
  return h('a', { href, download: '', class: 'download' }, label);
}

export const fmt = (v, d = 4) => (v == null ? '–' : typeof v === 'number' ? Number(v.toPrecision(d)).toString() : String(v));

export function jobProgress(job) {
  const bar = h('progress', { max: 1, value: job?.progress || 0, 'aria-label': 'job progress' });
  const text = h('span', { role: 'status', 'aria-live': 'polite' });
  const update = (j) => { bar.value = j.progress || 0; text.textContent = `${j.state}${j.stage ? `: ${j.stage}` : ''}`; };
  if (job) update(job);
  return { element: h('div', { class: 'row' }, bar, text), update };
}
