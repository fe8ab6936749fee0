// The map engineer's review page (docs/review.md). Plain JS over the JSON API of hdmapd's HTTP
// port: POST /api/v1/<Method> with the gRPC request message as proto3 JSON.
'use strict';

const $ = (sel) => document.querySelector(sel);
const el = (tag, attrs = {}, ...children) => {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === 'class') e.className = v; else if (k.startsWith('on')) e.addEventListener(k.slice(2), v); else e.setAttribute(k, v);
  }
  for (const c of children) e.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return e;
};

const TYPE_NAMES = { CHANGE_ADDED: 'added', CHANGE_REMOVED: 'removed', CHANGE_CHANGED: 'changed' };
const TYPE_COLORS = { CHANGE_ADDED: '#1a9850', CHANGE_REMOVED: '#d73027', CHANGE_CHANGED: '#f08c00' };
const STATE_NAMES = { REGION_CANDIDATE: 'candidate', REGION_CONFIRMED: 'confirmed' };
const REVIEW_NAMES = { REVIEW_PENDING: 'pending', REVIEW_ACCEPTED: 'accepted', REVIEW_REJECTED: 'rejected' };
const JOB_STATE_NAMES = { JOB_QUEUED: 'queued', JOB_RUNNING: 'running', JOB_SUCCEEDED: 'succeeded', JOB_FAILED: 'failed', JOB_CANCELLED: 'cancelled' };

const state = {
  session: null, maps: [], map: null, mapInfo: null,
  regions: [], nextToken: '', selected: null, layers: new Map(), tiles: new Map(),
  jobsTimer: null, listSeq: 0,
};

// ------------------------------------------------------------------ API
class ApiError extends Error {
  constructor(status, code, message) { super(message); this.status = status; this.code = code; }
}

async function request(path, options = {}) {
  let res;
  try {
    res = await fetch(path, { credentials: 'same-origin', ...options });
  } catch (e) {
    throw new ApiError(0, 'UNAVAILABLE', 'the server cannot be reached (' + e.message + ')');
  }
  const text = await res.text();
  let body = null;
  try { body = text ? JSON.parse(text) : {}; } catch (e) { body = { message: text }; }
  if (!res.ok) throw new ApiError(res.status, body.code || String(res.status), body.message || res.statusText);
  return body;
}

function rpc(method, body = {}) {
  return request('/api/v1/' + method, {
    method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(body),
  });
}

function showError(e) {
  if (e instanceof ApiError && e.status === 401) { showLogin(e.message); return; }
  const b = $('#banner');
  b.className = '';
  b.textContent = (e.code ? e.code + ': ' : '') + e.message;
  b.hidden = false;
}
function showInfo(text) {
  const b = $('#banner');
  b.className = 'info';
  b.textContent = text;
  b.hidden = false;
}
function clearBanner() { $('#banner').hidden = true; }

// ------------------------------------------------------------------ session
function showLogin(message) {
  $('#login').hidden = false;
  $('#login-error').textContent = message && message !== 'not signed in' ? message : '';
  $('#token').focus();
}

async function login(ev) {
  ev.preventDefault();
  try {
    state.session = await request('/api/login', {
      method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify({ token: $('#token').value }),
    });
    $('#token').value = '';
    $('#login').hidden = true;
    await start();
  } catch (e) {
    $('#login-error').textContent = e.message;
  }
}

async function logout() {
  await request('/api/logout', { method: 'POST', headers: { 'Content-Type': 'application/json' }, body: '{}' }).catch(() => {});
  location.hash = '';
  location.reload();
}

const canReview = () => state.session && (state.session.role === 'engineer' || state.session.role === 'admin');

// ------------------------------------------------------------------ URL state
function readHash() {
  const p = new URLSearchParams(location.hash.slice(1));
  return Object.fromEntries(p.entries());
}
function writeHash() {
  const p = new URLSearchParams();
  if (state.map) p.set('map', state.map);
  const f = new FormData($('#filters'));
  for (const [k, v] of f.entries()) if (v && !(k === 'min_confidence' && Number(v) === 0)) p.set(k, v);
  if (state.selected) p.set('region', state.selected);
  const c = leaflet.getCenter();
  p.set('at', [c.lng.toFixed(1), c.lat.toFixed(1), leaflet.getZoom()].join(','));
  history.replaceState(null, '', '#' + p.toString());
}
function applyHashToFilters(h) {
  const form = $('#filters');
  for (const name of ['type', 'state', 'review', 'min_confidence', 'since', 'until']) {
    if (h[name] !== undefined) form.elements[name].value = h[name];
  }
  form.elements.view.checked = h.view === 'on';
}

// ------------------------------------------------------------------ map view (map frame, metres)
const leaflet = L.map('map', { crs: L.CRS.Simple, minZoom: -6, maxZoom: 6, zoomSnap: 0.25, attributionControl: false });
leaflet.setView([0, 0], 0);
const tileLayer = L.layerGroup().addTo(leaflet);
const regionLayer = L.layerGroup().addTo(leaflet);

function regionStyle(r) {
  const selected = r.region_id === state.selected;
  return {
    color: r.review === 'REVIEW_REJECTED' ? '#7a828a' : TYPE_COLORS[r.type] || '#444',
    weight: selected ? 4 : 2,
    dashArray: r.state === 'REGION_CANDIDATE' ? '6 4' : null,
    fillOpacity: r.review === 'REVIEW_ACCEPTED' ? 0.45 : 0.15,
  };
}

function drawRegions() {
  regionLayer.clearLayers();
  state.layers.clear();
  for (const r of state.regions) {
    const rect = L.rectangle([[r.bbox_min.y, r.bbox_min.x], [r.bbox_max.y, r.bbox_max.x]], regionStyle(r));
    rect.on('click', () => select(r.region_id, false));
    rect.bindTooltip(`${TYPE_NAMES[r.type] || r.type} · ${r.volume_m3.toFixed(1)} m³`);
    rect.addTo(regionLayer);
    state.layers.set(r.region_id, rect);
  }
}

let tilesSeq = 0;
async function loadTiles() {
  if (!state.mapInfo) return;
  const seq = ++tilesSeq;
  const b = leaflet.getBounds();
  const size = state.mapInfo.tile_layout.tile_size_m;
  const box = { min_x: b.getWest(), min_y: b.getSouth(), max_x: b.getEast(), max_y: b.getNorth() };
  if ((box.max_x - box.min_x) / size * (box.max_y - box.min_y) / size > 4000) return;  // zoom in to see tiles
  try {
    const wanted = new Map();
    let token = '';
    do {
      const r = await rpc('ListTiles', { map_id: state.map, region: { map_box: box }, page_size: 1000, page_token: token });
      for (const t of r.tiles) if (!t.deleted) wanted.set(`${t.key.ix},${t.key.iy}`, t);
      token = r.next_page_token;
    } while (token && seq === tilesSeq);
    if (seq !== tilesSeq) return;
    for (const [k, layer] of state.tiles) {
      const t = wanted.get(k);
      if (!t || String(t.version) !== layer.version) { tileLayer.removeLayer(layer.overlay); state.tiles.delete(k); }
    }
    for (const [k, t] of wanted) {
      if (state.tiles.has(k)) continue;
      const ix = t.key.ix || 0, iy = t.key.iy || 0;
      const url = `/api/v1/maps/${encodeURIComponent(state.map)}/tiles/${ix}/${iy}/raster.png?version=${t.version}`;
      const overlay = L.imageOverlay(url, [[iy * size, ix * size], [(iy + 1) * size, (ix + 1) * size]], { className: 'tile-raster' });
      overlay.addTo(tileLayer);
      state.tiles.set(k, { overlay, version: String(t.version) });
    }
  } catch (e) { showError(e); }
}

let geoTimer = null;
leaflet.on('mousemove', (ev) => {
  const x = ev.latlng.lng, y = ev.latlng.lat;
  $('#cursor').textContent = `x ${x.toFixed(1)} y ${y.toFixed(1)}`;
  clearTimeout(geoTimer);
  geoTimer = setTimeout(async () => {
    try {
      const g = await request(`/api/v1/maps/${encodeURIComponent(state.map)}/geo?x=${x}&y=${y}`);
      $('#cursor').textContent = `x ${x.toFixed(1)} y ${y.toFixed(1)} · ${g.lat_deg.toFixed(7)}, ${g.lon_deg.toFixed(7)}`;
    } catch (e) { /* a map without geo-referencing: the map frame only */ }
  }, 150);
});
leaflet.on('moveend', () => {
  loadTiles();
  if ($('#filters').elements.view.checked) loadRegions();
  if (state.map) writeHash();
});

// ------------------------------------------------------------------ regions
function filterRequest() {
  const f = $('#filters').elements;
  const req = { map_id: state.map, page_size: 100 };
  if (f.type.value) req.type = f.type.value;
  if (f.state.value) req.state = f.state.value;
  if (f.review.value) req.review = f.review.value;
  if (Number(f.min_confidence.value) > 0) req.min_confidence = Number(f.min_confidence.value);
  if (f.since.value) req.since_ns = String(Date.parse(f.since.value) * 1e6);
  if (f.until.value) req.until_ns = String(Date.parse(f.until.value) * 1e6);
  if (f.view.checked) {
    const b = leaflet.getBounds();
    req.region = { map_box: { min_x: b.getWest(), min_y: b.getSouth(), max_x: b.getEast(), max_y: b.getNorth() } };
  }
  return req;
}

function updateGeoJsonLink() {
  const req = filterRequest();
  const p = new URLSearchParams();
  for (const k of ['type', 'state', 'review', 'min_confidence', 'since_ns', 'until_ns']) if (req[k] !== undefined) p.set(k, req[k]);
  const a = $('#geojson');
  a.href = `/api/v1/maps/${encodeURIComponent(state.map)}/regions.geojson?${p}`;
  a.download = `${state.map}-regions.geojson`;
}

async function loadRegions(append = false) {
  if (!state.map) return;
  const seq = ++state.listSeq;
  const req = filterRequest();
  if (append) req.page_token = state.nextToken;
  try {
    const r = await rpc('ListChangeReports', req);
    if (seq !== state.listSeq) return;
    state.regions = append ? state.regions.concat(r.regions) : r.regions;
    state.nextToken = r.next_page_token;
    renderList();
    drawRegions();
    updateGeoJsonLink();
    if (state.selected && state.regions.some((x) => x.region_id === state.selected)) showDetail();
  } catch (e) { showError(e); }
}

function renderList() {
  const ol = $('#regions');
  ol.replaceChildren();
  for (const r of state.regions) {
    const li = el('li', { 'data-region': r.region_id, onclick: () => select(r.region_id, true) },
      el('span', { class: 'swatch t-' + r.type }),
      el('span', {}, `${TYPE_NAMES[r.type] || r.type} ${r.volume_m3.toFixed(1)} m³`),
      el('span', { class: 'tag ' + r.state }, STATE_NAMES[r.state] || r.state),
      el('span', { class: 'tag ' + r.review }, REVIEW_NAMES[r.review] || r.review),
      el('span', { class: 'muted' }, (r.confidence * 100).toFixed(0) + '%'));
    if (r.region_id === state.selected) li.classList.add('selected');
    ol.append(li);
  }
  $('#count').textContent = `${state.regions.length} region${state.regions.length === 1 ? '' : 's'}${state.nextToken ? ' (more)' : ''}`;
  $('#more').hidden = !state.nextToken;
}

function select(regionId, pan) {
  state.selected = regionId;
  for (const li of document.querySelectorAll('#regions li')) li.classList.toggle('selected', li.dataset.region === regionId);
  for (const r of state.regions) state.layers.get(r.region_id)?.setStyle(regionStyle(r));
  const li = document.querySelector(`#regions li[data-region="${CSS.escape(regionId)}"]`);
  li?.scrollIntoView({ block: 'nearest' });
  const r = current();
  if (pan && r) leaflet.panTo([(r.bbox_min.y + r.bbox_max.y) / 2, (r.bbox_min.x + r.bbox_max.x) / 2]);
  showDetail();
  writeHash();
}

const current = () => state.regions.find((r) => r.region_id === state.selected);
const fmtTime = (ns) => (ns && ns !== '0' ? new Date(Number(BigInt(ns) / 1000000n)).toISOString().replace('T', ' ').slice(0, 19) + ' UTC' : '–');

function showDetail() {
  const r = current();
  const d = $('#detail');
  if (!r) { d.hidden = true; return; }
  const row = (k, v) => [el('dt', {}, k), el('dd', {}, v)];
  const jobs = el('dd', {});
  for (const j of r.job_ids) jobs.append(el('a', { href: '#', onclick: (ev) => { ev.preventDefault(); showTab('jobs'); showJob(j); } }, j), ' ');
  const size = ['x', 'y', 'z'].map((a) => (r.bbox_max[a] - r.bbox_min[a]).toFixed(1)).join(' × ');
  d.replaceChildren(
    el('h3', {}, `${TYPE_NAMES[r.type] || r.type} region ${r.region_id}`),
    el('dl', {},
      ...row('state', `${STATE_NAMES[r.state] || r.state}, review ${REVIEW_NAMES[r.review] || r.review}`),
      ...row('confidence', (r.confidence * 100).toFixed(1) + ' %'),
      ...row('size', `${size} m (${r.volume_m3.toFixed(2)} m³)`),
      ...row('box', `(${r.bbox_min.x.toFixed(1)}, ${r.bbox_min.y.toFixed(1)}) – (${r.bbox_max.x.toFixed(1)}, ${r.bbox_max.y.toFixed(1)}), z ${r.bbox_min.z.toFixed(1)}…${r.bbox_max.z.toFixed(1)}`),
      ...row('lat/lon', `${r.centroid_lat_deg.toFixed(7)}, ${r.centroid_lon_deg.toFixed(7)}`),
      ...row('support', `${r.supporting_frames} looks in ${r.supporting_logs} drive${r.supporting_logs === 1 ? '' : 's'}`),
      ...row('first seen', fmtTime(r.first_seen_ns)),
      ...row('last seen', fmtTime(r.last_seen_ns)),
      el('dt', {}, 'drives'), jobs,
      ...(r.reviewer ? row('reviewed by', `${r.reviewer}${r.review_comment ? ': ' + r.review_comment : ''}`) : [])),
    el('div', { class: 'compare' },
      el('figure', {}, el('div', { class: 'view', id: 'view-before' }), el('figcaption', { id: 'caption-before' }, 'before the drive')),
      el('figure', {}, el('div', { class: 'view', id: 'view-after' }), el('figcaption', { id: 'caption-after' }, 'now')),
      el('figure', {}, el('div', { class: 'view evidence', id: 'view-evidence' }),
        el('figcaption', {}, 'the drives\' evidence: ', el('span', { id: 'evidence-summary' }, '…')))),
    el('textarea', { id: 'comment', placeholder: 'comment (optional)', 'aria-label': 'review comment' }),
    el('div', { class: 'actions' },
      el('button', { type: 'button', class: 'accept', id: 'accept', onclick: () => review('REVIEW_ACCEPT') }, 'Accept (a)'),
      el('button', { type: 'button', class: 'reject', id: 'reject', onclick: () => review('REVIEW_REJECT') }, 'Reject (r)')),
    el('p', { id: 'review-result', class: 'muted' }));
  const decided = r.review !== 'REVIEW_PENDING';
  for (const b of d.querySelectorAll('.actions button')) {
    b.disabled = decided;
    b.title = decided ? 'already reviewed' : '';
  }
  if (!canReview()) {  // a reader looks; the server refuses ReviewChange to it anyway
    d.querySelector('.actions').remove();
    d.querySelector('#comment').remove();
    d.append(el('p', { class: 'muted', id: 'read-only' }, `Your role (${state.session.role}) can look at changes, not review them.`));
  }
  d.hidden = false;
  describeDrives(r, jobs);
  compareViews(r);
}

// The region's drives: the logs that support it and those that contradict it (from its evidence),
// each with its job, vehicle and time when the caller may see jobs.
async function describeDrives(r, dd) {
  const seq = r.region_id;
  let evidence = { supporting_log_ids: [], contradicting_log_ids: [], held_tiles: [], cells: [] };
  try {
    evidence = (await rpc('GetChangeReport', { map_id: state.map, region_id: r.region_id, include_evidence: true })).evidence;
  } catch (e) { showError(e); }
  const byLog = new Map();
  if (canReview()) {
    try {
      for (const j of (await rpc('ListJobs', { map_id: state.map, page_size: 1000 })).jobs) if (j.log_id) byLog.set(j.log_id, j);
    } catch (e) { /* the ids stay */ }
  }
  if (state.selected !== seq) return;
  const line = (log, how) => {
    const j = byLog.get(log);
    const parts = [el('span', { class: 'tag ' + how }, how), ' ', log];
    if (j) {
      parts.push(' (', j.vehicle_id || '–', ', ', fmtTime(j.created_ns), ', ',
        el('a', { href: '#', onclick: (ev) => { ev.preventDefault(); showTab('jobs'); showJob(j.job_id); } }, j.job_id), ')');
    }
    return el('div', { class: 'drive ' + how }, ...parts);
  };
  dd.replaceChildren(...evidence.supporting_log_ids.map((l) => line(l, 'supports')),
    ...evidence.contradicting_log_ids.map((l) => line(l, 'contradicts')));
  if (!dd.childNodes.length) {  // a region stored without evidence: its jobs
    for (const j of r.job_ids) dd.append(el('div', {}, el('a', { href: '#', onclick: (ev) => { ev.preventDefault(); showTab('jobs'); showJob(j); } }, j)));
  }
  const held = $('#evidence-summary');
  if (held) {
    held.textContent = `${evidence.cells.length} cells in ${evidence.held_tiles.length} tile${evidence.held_tiles.length === 1 ? '' : 's'}` +
      (evidence.applied ? ', applied to the map' : ', held aside');
  }
  drawEvidence(r, evidence);
}

// Before / after: the region's surroundings at the map version before its first drive's commit
// and at the latest version, from the same tile rasters as the map, with the region outlined.
function regionView(r) {
  const margin = Math.max(5, 0.5 * Math.max(r.bbox_max.x - r.bbox_min.x, r.bbox_max.y - r.bbox_min.y));
  const view = { x0: r.bbox_min.x - margin, y0: r.bbox_min.y - margin };
  view.side = Math.max(r.bbox_max.x - r.bbox_min.x, r.bbox_max.y - r.bbox_min.y) + 2 * margin;
  view.x1 = view.x0 + view.side;
  view.y1 = view.y0 + view.side;
  return view;
}

// Fills a square view box with tile rasters (url per tile key) and the region's outline.
function fillView(box, r, view, tiles, urlOf) {
  const size = state.mapInfo.tile_layout.tile_size_m;
  const px = box.clientWidth / view.side;  // px per metre
  const imgs = tiles.map((k) => {
    const ix = k.ix || 0, iy = k.iy || 0;
    const img = el('img', { alt: '', src: urlOf(ix, iy) });
    Object.assign(img.style, { left: (ix * size - view.x0) * px + 'px', top: (view.y1 - (iy + 1) * size) * px + 'px',
      width: size * px + 'px', height: size * px + 'px' });
    return img;
  });
  const outline = el('div', { class: 'outline t-' + r.type });
  Object.assign(outline.style, { left: (r.bbox_min.x - view.x0) * px + 'px', top: (view.y1 - r.bbox_max.y) * px + 'px',
    width: (r.bbox_max.x - r.bbox_min.x) * px + 'px', height: (r.bbox_max.y - r.bbox_min.y) * px + 'px' });
  box.replaceChildren(...imgs, outline);
  box.dataset.tiles = String(imgs.length);
}

function drawEvidence(r, evidence) {
  const box = $('#view-evidence');
  if (!box || state.selected !== r.region_id) return;
  const m = encodeURIComponent(state.map), id = encodeURIComponent(r.region_id);
  fillView(box, r, regionView(r), evidence.held_tiles.map((t) => t.key),
    (ix, iy) => `/api/v1/maps/${m}/regions/${id}/evidence/${ix}/${iy}/raster.png`);
}

async function compareViews(r) {
  const view = regionView(r);
  let before = 0n;
  try {
    const { job } = await rpc('GetJob', { job_id: r.job_ids[0] });
    if (job.result && BigInt(job.result.map_version || 0) > 0n) before = BigInt(job.result.map_version) - 1n;
  } catch (e) { /* no job access: only "now" */ }
  const draw = async (id, atVersion) => {
    const box = $('#' + id);
    if (!box) return;
    const t = await rpc('ListTiles', { map_id: state.map, at_map_version: String(atVersion),
      region: { map_box: { min_x: view.x0, min_y: view.y0, max_x: view.x1, max_y: view.y1 } }, page_size: 100 });
    if (state.selected !== r.region_id) return;
    const live = t.tiles.filter((x) => !x.deleted);
    const version = new Map(live.map((x) => [`${x.key.ix || 0},${x.key.iy || 0}`, x.version]));
    fillView(box, r, view, live.map((x) => x.key),
      (ix, iy) => `/api/v1/maps/${encodeURIComponent(state.map)}/tiles/${ix}/${iy}/raster.png?version=${version.get(`${ix},${iy}`)}`);
  };
  try {
    if (before > 0n) {
      await draw('view-before', before);
      $('#caption-before').textContent = `before: map version ${before}`;
    } else {
      $('#caption-before').textContent = 'before: not available';
    }
    await draw('view-after', 0);
    $('#caption-after').textContent = `now: map version ${state.mapInfo.map_version}`;
  } catch (e) { showError(e); }
}

async function review(decision) {
  const r = current();
  if (!r || !canReview() || r.review !== 'REVIEW_PENDING') return;
  try {
    const res = await rpc('ReviewChange', { map_id: state.map, region_id: r.region_id, decision, comment: $('#comment')?.value || '' });
    Object.assign(r, res.region);
    renderList();
    drawRegions();
    showDetail();
    $('#review-result').textContent = res.apply_pending
      ? 'Accepted: an apply job will publish it.' : decision === 'REVIEW_ACCEPT' ? 'Accepted.' : 'Rejected.';
    clearBanner();
    if (res.apply_pending) watchPublish(r.region_id);
  } catch (e) { showError(e); }
}

// After an accept under the review policy: the apply job publishes the region in a new map
// version; show it and reload the tiles it changed.
async function watchPublish(regionId) {
  const deadline = Date.now() + 120000;
  const result = (...parts) => { if (state.selected === regionId) $('#review-result').replaceChildren(...parts); };
  const jobLink = (j) => el('a', { href: '#', onclick: (ev) => { ev.preventDefault(); showTab('jobs'); showJob(j.job_id); } }, j.job_id);
  while (Date.now() < deadline && state.map) {
    try {
      const jobs = (await rpc('ListJobs', { map_id: state.map, page_size: 100, include_results: true })).jobs;
      const apply = jobs.find((j) => j.kind === 'JOB_KIND_REVIEW_APPLY' && j.target_id === regionId);
      if (apply && apply.state === 'JOB_SUCCEEDED') {
        const info = (await rpc('GetMapInfo', { map_id: state.map })).map;
        state.mapInfo = info;
        $('#map-version').textContent = `version ${info.map_version}`;
        await loadTiles();
        const mv = apply.result && apply.result.map_version !== '0' ? apply.result.map_version : info.map_version;
        result('Published by apply job ', jobLink(apply), ` in map version ${mv}.`);
        const r = current();
        if (r && r.region_id === regionId) compareViews(r);
        return;
      }
      if (apply && (apply.state === 'JOB_FAILED' || apply.state === 'JOB_CANCELLED')) {
        result('Apply job ', jobLink(apply), ` ${JOB_STATE_NAMES[apply.state]}${apply.error ? ': ' + apply.error : ''}.`);
        return;
      }
      if (apply) result('Accepted: apply job ', jobLink(apply), ` is ${JOB_STATE_NAMES[apply.state]}.`);
    } catch (e) { showError(e); return; }
    await new Promise((ok) => setTimeout(ok, 1000));
  }
}

function step(delta) {
  if (!state.regions.length) return;
  let i = state.regions.findIndex((r) => r.region_id === state.selected);
  i = i < 0 ? 0 : Math.min(state.regions.length - 1, Math.max(0, i + delta));
  select(state.regions[i].region_id, true);
}

document.addEventListener('keydown', (ev) => {
  if (ev.target.closest('input, textarea, select') || ev.ctrlKey || ev.metaKey || ev.altKey || !$('#login').hidden) return;
  const actions = {
    j: () => step(1), k: () => step(-1), a: () => review('REVIEW_ACCEPT'), r: () => review('REVIEW_REJECT'),
    c: () => $('#comment')?.focus(),
    f: () => { const r = current(); if (r) leaflet.fitBounds([[r.bbox_min.y, r.bbox_min.x], [r.bbox_max.y, r.bbox_max.x]], { maxZoom: 4, padding: [40, 40] }); },
  };
  if (actions[ev.key]) { ev.preventDefault(); actions[ev.key](); }
});

// ------------------------------------------------------------------ jobs
function showTab(name) {
  for (const b of document.querySelectorAll('#tabs button')) b.classList.toggle('active', b.dataset.tab === name);
  $('#tab-regions').hidden = name !== 'regions';
  $('#tab-jobs').hidden = name !== 'jobs';
  clearInterval(state.jobsTimer);
  if (name === 'jobs') { refreshJobs(); state.jobsTimer = setInterval(refreshJobs, 2000); }
}

async function refreshJobs() {
  try {
    const r = await rpc('ListJobs', { map_id: state.map, page_size: 50 });
    const ol = $('#jobs');
    ol.replaceChildren();
    for (const j of r.jobs) {
      const p = j.progress || {};
      const pct = p.frames_total > 0 ? Math.round(100 * p.frames_done / p.frames_total) : (j.state === 'JOB_SUCCEEDED' ? 100 : 0);
      const bar = el('span', { class: 'progress', title: `${p.stage || ''} ${pct}%` }, el('span', {}));
      bar.firstChild.style.width = pct + '%';
      ol.append(el('li', { 'data-job': j.job_id, onclick: () => showJob(j.job_id) },
        el('span', { class: 'tag' }, JOB_STATE_NAMES[j.state] || j.state), el('span', {}, j.job_id), bar,
        el('span', { class: 'muted' }, j.kind === 'JOB_KIND_REVIEW_APPLY' ? 'apply ' + j.target_id : j.kind === 'JOB_KIND_REVERT' ? 'revert ' + j.target_id : j.log_id)));
    }
  } catch (e) { showError(e); }
}

async function showJob(jobId) {
  try {
    const { job } = await rpc('GetJob', { job_id: jobId });
    const res = job.result || {};
    const reasons = {};
    for (const f of res.frames || []) if (!f.accepted) reasons[f.reject_reason || 'rejected'] = (reasons[f.reject_reason || 'rejected'] || 0) + 1;
    const row = (k, v) => [el('dt', {}, k), el('dd', {}, v)];
    $('#job-detail').replaceChildren(
      el('h3', {}, 'Job ' + job.job_id),
      el('dl', {},
        ...row('state', (JOB_STATE_NAMES[job.state] || job.state) + (job.error ? ': ' + job.error : '')),
        ...row('log', `${job.log_id || '–'} (${job.vehicle_id || '–'})`),
        ...row('stage', job.progress ? `${job.progress.stage} ${job.progress.frames_done}/${job.progress.frames_total}` : '–'),
        ...row('frames', res.frames_total !== undefined ? `${res.frames_accepted} accepted, ${res.frames_rejected} rejected of ${res.frames_total}` : '–'),
        ...row('rejected because', Object.entries(reasons).map(([k, n]) => `${k} ×${n}`).join(', ') || '–'),
        ...row('commit', res.map_version && res.map_version !== '0' ? `map version ${res.map_version}, ${res.tiles_updated} tiles` : '–'),
        ...row('report', res.report_id || '–'),
        ...row('created', fmtTime(job.created_ns)), ...row('updated', fmtTime(job.updated_ns))));
    $('#job-detail').hidden = false;
    for (const li of document.querySelectorAll('#jobs li')) li.classList.toggle('selected', li.dataset.job === jobId);
  } catch (e) { showError(e); }
}

// ------------------------------------------------------------------ start-up
async function openMap(mapId, hash = {}) {
  state.map = mapId;
  state.selected = hash.region || null;
  for (const [, t] of state.tiles) tileLayer.removeLayer(t.overlay);
  state.tiles.clear();
  try {
    state.mapInfo = (await rpc('GetMapInfo', { map_id: mapId })).map;
    $('#map-version').textContent = `version ${state.mapInfo.map_version}`;
  } catch (e) { showError(e); return; }
  if (hash.at) {
    const [x, y, z] = hash.at.split(',').map(Number);
    leaflet.setView([y, x], z);
  } else {
    const t = await rpc('ListTiles', { map_id: mapId, page_size: 1000 }).catch(() => ({ tiles: [] }));
    const size = state.mapInfo.tile_layout.tile_size_m;
    const keys = t.tiles.filter((x) => !x.deleted).map((x) => [x.key.ix || 0, x.key.iy || 0]);
    if (keys.length) {
      const xs = keys.map((k) => k[0]), ys = keys.map((k) => k[1]);
      leaflet.fitBounds([[Math.min(...ys) * size, Math.min(...xs) * size], [(Math.max(...ys) + 1) * size, (Math.max(...xs) + 1) * size]]);
    }
  }
  await loadRegions();
  loadTiles();
  if (state.selected) select(state.selected, !hash.at);
  writeHash();
}

async function start() {
  $('#who').textContent = `${state.session.name} (${state.session.role})`;
  $('#logout').hidden = !state.session.auth;
  try {
    const r = await rpc('ListMaps', { page_size: 1000 });
    state.maps = r.maps.map((m) => m.map_id);
  } catch (e) { showError(e); return; }
  const sel = $('#map-select');
  sel.replaceChildren(...state.maps.map((m) => el('option', { value: m }, m)));
  if (!state.maps.length) { showInfo('No maps on this server yet.'); return; }
  const h = readHash();
  applyHashToFilters(h);
  const mapId = state.maps.includes(h.map) ? h.map : state.maps[0];
  sel.value = mapId;
  await openMap(mapId, h);
}

$('#login-form').addEventListener('submit', login);
$('#logout').addEventListener('click', logout);
$('#map-select').addEventListener('change', (ev) => openMap(ev.target.value));
$('#filters').addEventListener('change', () => { loadRegions(); writeHash(); });
$('#filters').addEventListener('submit', (ev) => ev.preventDefault());
$('#more').addEventListener('click', () => loadRegions(true));
for (const b of document.querySelectorAll('#tabs button')) b.addEventListener('click', () => showTab(b.dataset.tab));

(async () => {
  try {
    state.session = await request('/api/session');
    await start();
  } catch (e) { showError(e); }
})();
