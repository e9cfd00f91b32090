// ROBUST operator's console (issue 17): plain JS, no library. The server sends a snapshot on
// connect (and after a lag), then station events and console events; this file folds them
// into `S` exactly as station::daemon::feed::FeedSnapshot::apply does, and redraws.
'use strict';

// Script errors, for the browser test (it also reads the browser's own log).
window.consoleErrors = [];
window.addEventListener('error', (e) => window.consoleErrors.push(String(e.message)));

const TOKEN = new URLSearchParams(location.search).get('token');
const withToken = (url) => TOKEN ? url + (url.includes('?') ? '&' : '?') + 'token=' + encodeURIComponent(TOKEN) : url;
const SEVERITIES = ['Info', 'Warning', 'Error', 'Critical'];
// A DEM frame to draw in before the first DEM arrives: 10 m around the pan axis.
const DEFAULT_GEOMETRY = { x_min: -5, y_max: 5, cell_m: 0.05, width: 200, height: 200 };

const S = {
  mode: 'live', feed: null, layers: {}, images: {}, plan: null, approved: false, canPlan: false,
  timeline: null, until: Infinity, lastLink: null, rates: { down: 0, up: 0 },
  view: null, follow: false, touched: false,
};
const $ = (id) => document.getElementById(id);
const canvas = $('dem');
const ctx = canvas.getContext('2d');
let dirty = { map: true, events: true, commands: true, survey: true, header: true };
const touch = (...parts) => { for (const p of parts) dirty[p] = true; };

function baseGeometry() {
  const h = S.layers.hillshade;
  return h ? h.geometry : DEFAULT_GEOMETRY;
}

// ---- world <-> screen -------------------------------------------------------------------
// World: metres in S. Base pixels: cells of the hillshade's grid. Screen: canvas pixels.
function fitView() {
  const g = baseGeometry();
  const scale = Math.min(canvas.width / g.width, canvas.height / g.height);
  S.view = { scale, ox: (canvas.width - g.width * scale) / 2, oy: (canvas.height - g.height * scale) / 2 };
  S.follow = false;
  touch('map');
}
function toScreen(x, y) {
  const g = baseGeometry(), v = S.view;
  return [((x - g.x_min) / g.cell_m) * v.scale + v.ox, ((g.y_max - y) / g.cell_m) * v.scale + v.oy];
}
function toWorld(sx, sy) {
  const g = baseGeometry(), v = S.view;
  return [g.x_min + ((sx - v.ox) / v.scale) * g.cell_m, g.y_max - ((sy - v.oy) / v.scale) * g.cell_m];
}
function metresPerPixel() { return baseGeometry().cell_m / S.view.scale; }
// Centres the view on (x, y), `widthM` metres across.
function placeView(x, y, widthM) {
  const g = baseGeometry();
  const scale = (canvas.width * g.cell_m) / widthM;
  S.view = { scale, ox: 0, oy: 0 };
  const [sx, sy] = toScreen(x, y);
  S.view.ox = canvas.width / 2 - sx;
  S.view.oy = canvas.height / 2 - sy;
}

// ---- folding events ---------------------------------------------------------------------
const emptyFeed = () => ({ sequence: 0, link: null, housekeeping: null, events: [], commands: [], images: [], fixes: [], progress: null, plans: [] });

function applyStation(e) {
  const f = S.feed;
  f.sequence += 1;
  switch (e.type) {
    case 'Link': noteLink(e); f.link = e; touch('header'); break;
    case 'Housekeeping': f.housekeeping = [e.time_s, e.housekeeping]; touch('header', 'map'); break;
    case 'LanderEvent': f.events.push([e.time_s, e.event]); touch('events', 'header'); break;
    case 'CommandSent': f.commands.push({ ticket: e.ticket, kind: e.kind, sent_wall_s: e.wall_s, answers: [], timed_out: false }); touch('commands'); break;
    case 'CommandAnswered': { const c = findCommand(e.ticket); if (c) c.answers.push(e.status); touch('commands'); break; }
    case 'CommandTimedOut': { const c = findCommand(e.ticket); if (c) c.timed_out = true; touch('commands'); break; }
    case 'ImageArchived': f.images.push(e); touch('survey'); break;
    case 'RoverFix':
      f.fixes.push([e.time_s, e.fix]);
      // Until the operator moves the map, it follows the rover.
      if (!S.touched) S.follow = true;
      touch('map'); break;
    case 'PathProgress': f.progress = [e.time_s, e.progress]; touch('map'); break;
    case 'PlanUplinked': f.plans.push(e); touch('map'); break;
    default: break;
  }
}
function findCommand(ticket) {
  const cs = S.feed.commands;
  for (let i = cs.length - 1; i >= 0; i--) if (cs[i].ticket === ticket) return cs[i];
  return null;
}
function noteLink(r) {
  const last = S.lastLink;
  if (last && r.wall_s > last.wall_s) {
    const dt = r.wall_s - last.wall_s;
    S.rates = { down: (r.stats.bytes_down - last.stats.bytes_down) / dt, up: (r.stats.bytes_up - last.stats.bytes_up) / dt };
  }
  S.lastLink = r;
}

function applySnapshot(snap) {
  S.mode = snap.mode;
  S.feed = snap.feed || emptyFeed();
  S.canPlan = snap.can_plan;
  S.timeline = snap.timeline;
  S.lastLink = S.feed.link;
  if (snap.plan) { S.plan = snap.plan[0]; S.approved = snap.plan[1]; }
  for (const [name, version, geometry] of snap.layers) setLayer(name, version, geometry);
  $('source').textContent = S.mode;
  if (S.timeline) setupTimeline();
  if (!S.touched && S.feed.fixes.length) S.follow = true;
  touch('map', 'events', 'commands', 'survey', 'header');
  showPlan();
}

function applyConsole(e) {
  switch (e.type) {
    case 'Layer': setLayer(e.name, e.version, e.geometry); break;
    case 'Plan': if (!S.plan || e.plan_id >= S.plan.plan_id) { S.plan = e; S.approved = false; showPlan(); touch('map'); } break;
    case 'Approved': if (S.plan && S.plan.plan_id === e.plan_id) { S.approved = true; showPlan(); } break;
    case 'Refused': $('operator-error').textContent = e.action + ' refused: ' + e.error; break;
    default: break;
  }
}

function setLayer(name, version, geometry) {
  const known = S.layers[name];
  if (known && known.version === version) return;
  const img = new Image();
  img.onload = () => { touch('map'); };
  img.src = withToken('api/layer/' + name + '?v=' + version);
  const firstBase = name === 'hillshade' && !known;
  S.layers[name] = { version, geometry, img };
  if (firstBase) fitView();
}

// ---- drawing ----------------------------------------------------------------------------
function visibleFixes() {
  const fixes = S.feed ? S.feed.fixes : [];
  if (!S.timeline || S.until === Infinity) return fixes;
  const at = S.timeline.fix_at;
  return fixes.filter((_, i) => at[i] <= S.until);
}

function drawLayer(name) {
  const l = S.layers[name];
  if (!l || !l.img.complete || !l.img.naturalWidth) return;
  const g = l.geometry;
  const [x0, y0] = toScreen(g.x_min, g.y_max);
  const [x1, y1] = toScreen(g.x_min + g.width * g.cell_m, g.y_max - g.height * g.cell_m);
  ctx.imageSmoothingEnabled = false;
  ctx.drawImage(l.img, x0, y0, x1 - x0, y1 - y0);
}

function polyline(points, colour, width, dash) {
  if (points.length < 2) return;
  ctx.strokeStyle = colour; ctx.lineWidth = width; ctx.setLineDash(dash || []);
  ctx.beginPath();
  points.forEach(([x, y], i) => { const [sx, sy] = toScreen(x, y); if (i) ctx.lineTo(sx, sy); else ctx.moveTo(sx, sy); });
  ctx.stroke(); ctx.setLineDash([]);
}

// The 2σ ellipse of a fix's (x, y) covariance [xx, xy, xh, yy, yh, hh].
function ellipse(fix) {
  const [xx, xy, , yy] = fix.covariance;
  const a = (xx + yy) / 2, b = Math.sqrt(((xx - yy) / 2) ** 2 + xy * xy);
  const l1 = Math.max(a + b, 0), l2 = Math.max(a - b, 0);
  const angle = 0.5 * Math.atan2(2 * xy, xx - yy);
  const [sx, sy] = toScreen(fix.pose.x, fix.pose.y);
  const k = 2 / metresPerPixel();
  ctx.strokeStyle = 'rgba(255,210,63,0.8)'; ctx.lineWidth = 1;
  ctx.beginPath();
  ctx.ellipse(sx, sy, Math.max(Math.sqrt(l1) * k, 1), Math.max(Math.sqrt(l2) * k, 1), -angle, 0, 2 * Math.PI);
  ctx.stroke();
}

function drawRover(fix) {
  const [sx, sy] = toScreen(fix.pose.x, fix.pose.y);
  const h = fix.pose.heading, len = Math.max(0.34 / metresPerPixel(), 8);
  ctx.fillStyle = '#ffd23f';
  ctx.beginPath(); ctx.arc(sx, sy, 4, 0, 2 * Math.PI); ctx.fill();
  ctx.strokeStyle = '#ffd23f'; ctx.lineWidth = 2;
  ctx.beginPath(); ctx.moveTo(sx, sy); ctx.lineTo(sx + len * Math.cos(h), sy - len * Math.sin(h)); ctx.stroke();
  // What the page shows, read back through the inverse transform: the browser test compares
  // it with the telemetry.
  const [wx, wy] = toWorld(sx, sy);
  const el = $('rover-fix');
  el.dataset.x = wx.toFixed(4); el.dataset.y = wy.toFixed(4);
  el.dataset.t = String(Date.now());
  // Which fix was drawn (the map is drawn on animation frames, a frame behind the data at times).
  el.dataset.fx = String(fix.pose.x); el.dataset.fy = String(fix.pose.y);
  const leds = fix.leds_used.toString(2).split('').filter((c) => c === '1').length;
  el.textContent = 'x ' + wx.toFixed(3) + ' m, y ' + wy.toFixed(3) + ' m, heading ' +
    (h * 180 / Math.PI).toFixed(1) + '°, σx ' + Math.sqrt(Math.max(fix.covariance[0], 0)).toFixed(3) +
    ' m, ' + leds + ' LEDs';
}

function drawScaleBar() {
  const mpp = metresPerPixel();
  const nice = [0.05, 0.1, 0.2, 0.5, 1, 2, 5, 10, 20];
  const len = nice.find((m) => m / mpp >= 80) || 20;
  const px = len / mpp, x = 16, y = canvas.height - 18;
  ctx.fillStyle = 'rgba(0,0,0,0.6)'; ctx.fillRect(x - 6, y - 16, px + 12, 26);
  ctx.strokeStyle = 'white'; ctx.lineWidth = 2;
  ctx.beginPath(); ctx.moveTo(x, y); ctx.lineTo(x + px, y); ctx.moveTo(x, y - 5); ctx.lineTo(x, y + 5);
  ctx.moveTo(x + px, y - 5); ctx.lineTo(x + px, y + 5); ctx.stroke();
  ctx.fillStyle = 'white'; ctx.font = '12px sans-serif';
  ctx.fillText(len + ' m', x + px / 2 - 12, y - 5);
}

function drawMap() {
  if (!S.view) fitView();
  const fixes = visibleFixes();
  const last = fixes.length ? fixes[fixes.length - 1][1] : null;
  if (last && S.follow) placeView(last.pose.x, last.pose.y, 8);
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  if ($('show-hillshade').checked) drawLayer('hillshade');
  if ($('show-sigma').checked) drawLayer('sigma');
  if ($('show-cost').checked) drawLayer('cost');
  const feed = S.feed;
  if (!feed) return;
  for (const p of feed.plans) polyline(p.poses, '#4fc3ff', 2);
  if (S.plan && !S.approved) polyline(S.plan.poses, '#ff8c1a', 2, [6, 4]);
  if (S.plan) {
    const [gx, gy] = toScreen(S.plan.goal[0], S.plan.goal[1]);
    ctx.strokeStyle = '#ff8c1a'; ctx.lineWidth = 2; ctx.strokeRect(gx - 5, gy - 5, 10, 10);
  }
  polyline(fixes.map(([, f]) => [f.pose.x, f.pose.y]), 'rgba(255,210,63,0.7)', 1.5);
  const recent = fixes.slice(-20);
  for (const [, f] of recent) ellipse(f);
  if (last) {
    // The tether from its anchor near the pan axis (planning's default, 0.3 m along +x).
    polyline([[0.3, 0], [last.pose.x, last.pose.y]], 'rgba(176,140,255,0.8)', 1, [3, 3]);
    drawRover(last);
  } else {
    const el = $('rover-fix');
    el.dataset.x = ''; el.dataset.y = '';
    el.textContent = S.feed.fixes.length ? 'no fix by this time' : 'no fix yet';
  }
  drawScaleBar();
}

// ---- panels -----------------------------------------------------------------------------
const fmtRate = (b) => b >= 1e6 ? (b / 1e6).toFixed(2) + ' MB/s' : b >= 1e3 ? (b / 1e3).toFixed(1) + ' kB/s' : b.toFixed(0) + ' B/s';
function drawHeader() {
  const f = S.feed; if (!f) return;
  const l = f.link;
  if (l) {
    const st = $('link-state');
    st.textContent = l.up ? 'link up' : 'link down';
    st.className = 'badge ' + (l.up ? 'up' : 'down');
    $('rate-down').textContent = fmtRate(S.rates.down);
    $('rate-up').textContent = fmtRate(S.rates.up);
    const s = l.stats;
    const useful = s.bytes_down ? (100 * (s.image_payload_bytes + s.telemetry_payload_bytes) / s.bytes_down).toFixed(1) + ' %' : '–';
    $('useful').textContent = useful;
    $('retx').textContent = s.retransmission_requests;
    $('chunks-req').textContent = s.chunks_requested;
    $('cmd-retries').textContent = s.command_retries;
    $('lost').textContent = s.sequence_gaps;
    $('rejected').textContent = s.packets_rejected;
  }
  const hk = f.housekeeping ? f.housekeeping[1] : null;
  const mode = hk ? hk.mode : '?';
  const m = $('mode'); m.textContent = mode; m.className = 'badge ' + mode;
  const safe = mode === 'Safe';
  $('safe').hidden = !safe;
  if (safe) {
    const critical = f.events.filter(([, e]) => e.severity === 'Critical').pop();
    const act = hk.last_activity;
    const outcome = act ? JSON.stringify(act.outcome) : '';
    $('safe-reason').textContent = (critical ? critical[1].code + ' ' + valuesText(critical[1].values) : 'no critical event received') +
      (act ? ' · last activity ' + act.kind + ' ' + outcome : '');
  }
}

const valuesText = (vs) => vs.map((v) => { const [k, x] = Object.entries(v)[0]; return k === 'F32' ? Number(x).toFixed(3) : String(x); }).join(', ');
const statusText = (s) => typeof s === 'string' ? s : Object.entries(s).map(([k, v]) => k + ' ' + (typeof v === 'string' ? v : JSON.stringify(v))).join('');

function row(cells, cls) {
  const tr = document.createElement('tr');
  if (cls) tr.className = cls;
  for (const [text, c] of cells) { const td = document.createElement('td'); td.textContent = text; if (c) td.className = c; tr.appendChild(td); }
  return tr;
}

function drawEvents() {
  const f = S.feed; if (!f) return;
  const min = Number($('event-severity').value);
  const text = $('event-filter').value.trim().toLowerCase();
  const at = S.timeline ? S.timeline.event_at : null;
  const body = document.createDocumentFragment();
  const shown = f.events
    .map((e, i) => [e, i])
    .filter(([[, e], i]) => SEVERITIES.indexOf(e.severity) >= min && (!at || at[i] <= S.until) &&
      (!text || (e.code + ' ' + e.severity).toLowerCase().includes(text)))
    .slice(-300).reverse();
  for (const [[t, e]] of shown) body.appendChild(row([[t.toFixed(1)], [e.severity, 'sev'], [e.code], [valuesText(e.values)]], e.severity));
  const tbody = $('events').tBodies[0]; tbody.replaceChildren(body);
}

function drawCommands() {
  const f = S.feed; if (!f) return;
  const body = document.createDocumentFragment();
  for (const c of f.commands.slice(-200).reverse()) {
    const answers = c.answers.map(statusText).join(' → ') + (c.timed_out ? ' timed out' : '');
    const last = c.answers.length ? statusText(c.answers[c.answers.length - 1]) : '';
    const cls = c.timed_out || /Rejected|Ended/.test(last) ? 'refused' : c.answers.length ? 'ok' : 'pending';
    body.appendChild(row([[String(c.ticket)], [c.kind], [answers || 'sent', cls]]));
  }
  $('commands').tBodies.length ? $('commands').tBodies[0].replaceChildren(body) : null;
}

function drawSurvey() {
  const f = S.feed; if (!f) return;
  const cells = new Map();
  let rings = 0, segments = 0;
  for (const im of f.images) {
    if (im.ring === null || im.segment === null) continue;
    rings = Math.max(rings, im.ring + 1); segments = Math.max(segments, im.segment + 1);
    const k = im.ring + ',' + im.segment;
    const c = cells.get(k) || {}; c[im.camera] = im; cells.set(k, c);
  }
  $('survey-count').textContent = f.images.length + ' images';
  const table = document.createDocumentFragment();
  const head = document.createElement('tr');
  head.appendChild(document.createElement('th'));
  for (let s = 0; s < segments; s++) { const th = document.createElement('th'); th.textContent = s; head.appendChild(th); }
  table.appendChild(head);
  for (let r = 0; r < rings; r++) {
    const tr = document.createElement('tr');
    const th = document.createElement('th'); th.textContent = 'ring ' + r; tr.appendChild(th);
    for (let s = 0; s < segments; s++) {
      const td = document.createElement('td');
      const c = cells.get(r + ',' + s);
      if (c) {
        td.className = c.left && c.right ? 'whole' : 'half';
        td.title = 'ring ' + r + ' segment ' + s + ': ' + Object.keys(c).join(' + ');
        const im = c.left || c.right;
        const img = document.createElement('img');
        img.alt = 'pair ' + im.pair_id; img.loading = 'lazy';
        img.src = withToken('api/image/' + im.image_id + '/thumbnail');
        img.onerror = () => { img.remove(); td.textContent = Object.keys(c).map((k) => k[0].toUpperCase()).join(''); };
        td.appendChild(img);
      }
      tr.appendChild(td);
    }
    table.appendChild(tr);
  }
  $('survey').replaceChildren(table);
}

function showPlan() {
  const p = S.plan, info = $('plan-info'), button = $('approve');
  if (!p) { info.textContent = S.canPlan ? 'click a goal on the DEM' : 'read-only replay'; button.disabled = true; return; }
  info.innerHTML = '';
  info.append('plan ' + p.plan_id + ' to (' + p.goal[0].toFixed(2) + ', ' + p.goal[1].toFixed(2) + ') m: length ' +
    p.length_m.toFixed(2) + ' m, cost ' + p.cost.toFixed(1) + ', max tilt ' + p.max_tilt_deg.toFixed(1) + '°, ' +
    p.poses.length + ' poses' + (S.approved ? ' — approved, uplinked' : ''));
  info.dataset.planId = p.plan_id; info.dataset.approved = S.approved;
  button.disabled = S.approved || !S.canPlan;
}

// ---- operator ---------------------------------------------------------------------------
async function post(path, body) {
  const r = await fetch(withToken(path), { method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(body) });
  const json = await r.json().catch(() => ({ error: 'HTTP ' + r.status }));
  if (!r.ok) throw new Error(json.error || ('HTTP ' + r.status));
  return json;
}
async function planTo(x, y) {
  $('operator-error').textContent = '';
  if (!S.canPlan) { $('operator-error').textContent = 'read-only replay: nothing is planned'; return; }
  $('plan-info').textContent = 'planning to (' + x.toFixed(2) + ', ' + y.toFixed(2) + ') m …';
  try {
    const p = await post('api/plan', { x, y });
    if (!S.plan || p.plan_id >= S.plan.plan_id) { S.plan = p; S.approved = false; }
    showPlan(); touch('map');
  } catch (e) { $('operator-error').textContent = e.message; showPlan(); }
}
$('approve').addEventListener('click', async () => {
  if (!S.plan) return;
  const id = S.plan.plan_id;
  if (!confirm('Uplink plan ' + id + ' (' + S.plan.length_m.toFixed(2) + ' m) and drive the rover?')) return;
  $('operator-error').textContent = '';
  try { await post('api/approve', { plan_id: id }); if (S.plan.plan_id === id) S.approved = true; showPlan(); touch('map'); }
  catch (e) { $('operator-error').textContent = e.message; }
});
$('goal-form').addEventListener('submit', (ev) => {
  ev.preventDefault();
  planTo(Number($('goal-x').value), Number($('goal-y').value));
});

// ---- map interaction --------------------------------------------------------------------
function canvasPoint(ev) {
  const r = canvas.getBoundingClientRect();
  return [(ev.clientX - r.left) * (canvas.width / r.width), (ev.clientY - r.top) * (canvas.height / r.height)];
}
let drag = null;
canvas.addEventListener('mousedown', (ev) => { drag = { p: canvasPoint(ev), moved: false }; });
canvas.addEventListener('mousemove', (ev) => {
  const [sx, sy] = canvasPoint(ev);
  const [x, y] = toWorld(sx, sy);
  const g = baseGeometry();
  $('cursor').textContent = 'x ' + x.toFixed(3) + ' m, y ' + y.toFixed(3) + ' m (cell ' +
    Math.floor((x - g.x_min) / g.cell_m) + ', ' + Math.floor((g.y_max - y) / g.cell_m) + ')';
  if (drag) {
    const dx = sx - drag.p[0], dy = sy - drag.p[1];
    if (Math.abs(dx) + Math.abs(dy) > 3) drag.moved = true;
    if (drag.moved) { S.view.ox += dx; S.view.oy += dy; drag.p = [sx, sy]; S.follow = false; S.touched = true; touch('map'); }
  }
});
canvas.addEventListener('mouseup', (ev) => {
  const d = drag; drag = null;
  if (d && !d.moved) { const [x, y] = toWorld(...canvasPoint(ev)); planTo(x, y); }
});
canvas.addEventListener('wheel', (ev) => {
  ev.preventDefault();
  const [sx, sy] = canvasPoint(ev);
  const k = ev.deltaY < 0 ? 1.25 : 0.8;
  S.view.ox = sx - (sx - S.view.ox) * k; S.view.oy = sy - (sy - S.view.oy) * k; S.view.scale *= k;
  S.follow = false; S.touched = true; touch('map');
}, { passive: false });
$('fit').addEventListener('click', () => { S.touched = true; fitView(); });
$('follow').addEventListener('click', () => { S.follow = true; touch('map'); });
for (const id of ['show-hillshade', 'show-sigma', 'show-cost']) $(id).addEventListener('change', () => touch('map'));
$('event-severity').addEventListener('change', () => touch('events'));
$('event-filter').addEventListener('input', () => touch('events'));

// ---- replay timeline --------------------------------------------------------------------
function setupTimeline() {
  const t = S.timeline;
  $('timeline').hidden = false;
  const scrub = $('scrub');
  const update = () => {
    const v = Number(scrub.value) / 1000;
    S.until = v >= 1 ? Infinity : v * t.end_s;
    const shownT = Math.min(S.until, t.end_s);
    const bin = t.link[Math.min(Math.floor(shownT / (t.link_bin_s || 1)), t.link.length - 1)] || { down_bytes: 0, up_bytes: 0, rejected: 0 };
    const hk = t.housekeeping.filter(([at]) => at <= shownT).pop();
    if (hk) S.feed.housekeeping = [hk[0], hk[1]];
    $('scrub-time').textContent = 't = ' + shownT.toFixed(1) + ' s of ' + t.end_s.toFixed(1) +
      ' s · link ↓ ' + fmtRate(bin.down_bytes) + ' ↑ ' + fmtRate(bin.up_bytes) + ' · rejected ' + bin.rejected;
    touch('map', 'events', 'header');
  };
  scrub.oninput = update;
  update();
}

// ---- connection -------------------------------------------------------------------------
function connect() {
  const source = new EventSource(withToken('api/events'));
  source.addEventListener('snapshot', (m) => applySnapshot(JSON.parse(m.data)));
  source.addEventListener('station', (m) => {
    if (S.feed) applyStation(JSON.parse(m.data).event);
    $('source').textContent = S.mode;
  });
  source.addEventListener('console', (m) => applyConsole(JSON.parse(m.data)));
  // The browser reconnects by itself; the server then sends a fresh snapshot.
  source.onopen = () => { $('source').textContent = S.mode; };
  source.onerror = () => {
    window.streamErrors = (window.streamErrors || 0) + 1;
    $('source').textContent = 'reconnecting';
  };
}

function frame() {
  if (dirty.map) { dirty.map = false; drawMap(); }
  if (dirty.header) { dirty.header = false; drawHeader(); }
  if (dirty.events) { dirty.events = false; drawEvents(); }
  if (dirty.commands) { dirty.commands = false; drawCommands(); }
  if (dirty.survey) { dirty.survey = false; drawSurvey(); }
  requestAnimationFrame(frame);
}

fitView();
connect();
requestAnimationFrame(frame);
