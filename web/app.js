// The teaching demo's page: plays the embedded synthetic clip (or a user's video, or a
// live MediaStream) on a canvas and draws the observed, true, predicted and baseline
// needle paths with the wasm layer's `drawPath`. The model runs in worker.js; this
// thread only decodes, draws and handles input.
import init, { drawPath, tipPixel } from './pkg/sutureformer_wasm.js';

const $ = (id) => document.getElementById(id);
const view = $('view');
const ctx = view.getContext('2d', { willReadFrequently: true });
const video = $('video');

// State the browser tests read (web/tests/e2e.mjs).
const demo = {
  mode: 'clip',
  firstPredictionAt: null,
  predictions: 0,
  shownFrame: -1,
  framesShown: 0,
  lastPaths: null,
  lastLatencyMs: null,
  errors: [],
  model: null,
  clip: null,
  videoDone: false,
  paused: false,
  live: { pushed: 0 },
};
window.__demo = demo;

function status(text) {
  $('status').textContent = text;
}

function fail(err) {
  const message = String(err && err.message ? err.message : err);
  demo.errors.push(message);
  status(`error: ${message}`);
}

// --- the inference worker -------------------------------------------------------------

// Started by index.html (request 0 is its `init`); a page without it starts one here.
const worker = window.__inference || new Worker('worker.js', { type: 'module' });
let nextId = 1;
const pending = new Map();
const initReply = new Promise((resolve, reject) => pending.set(0, { resolve, reject }));
worker.onmessage = (e) => {
  const { id, ok, ...rest } = e.data;
  const p = pending.get(id);
  pending.delete(id);
  if (ok) p.resolve(rest);
  else p.reject(new Error(rest.message));
};
if (window.__inference) for (const e of window.__inferenceEarly.splice(0)) worker.onmessage(e);
else worker.postMessage({ id: 0, type: 'init' });
function call(type, args = {}, transfer = []) {
  const id = nextId++;
  return new Promise((resolve, reject) => {
    pending.set(id, { resolve, reject });
    worker.postMessage({ id, type, ...args }, transfer);
  });
}

// --- drawing --------------------------------------------------------------------------

const toggles = ['observed', 'truth', 'prediction', 'baseline'];
function shown(kind) {
  return $(`show-${kind}`).checked;
}

// Interleaved points `xy` restricted to points [from, to).
function slice(xy, from, to) {
  return xy.slice(2 * from, 2 * to);
}

function withStart(start, xy) {
  const out = new Float64Array(xy.length + 2);
  out.set(start, 0);
  out.set(xy, 2);
  return out;
}

function lineWidth() {
  return Math.max(2, view.width / 300);
}

// paths: {observed, truth, prediction, baseline} (interleaved Float64Arrays or null)
function drawPaths(paths) {
  demo.lastPaths = paths;
  for (const kind of ['truth', 'baseline', 'observed', 'prediction']) {
    const xy = paths[kind];
    if (xy && xy.length >= 2 && shown(kind)) drawPath(ctx, xy, kind, lineWidth());
  }
}

// FPS over the last second of shown frames.
const shownAt = [];
function frameShown(t) {
  const now = performance.now();
  shownAt.push(now);
  while (shownAt.length && shownAt[0] < now - 1000) shownAt.shift();
  demo.shownFrame = t;
  demo.framesShown += 1;
  $('stat-frame').textContent = String(t);
  $('stat-fps').textContent = String(shownAt.length);
}

function latency(ms) {
  demo.lastLatencyMs = ms;
  $('stat-latency').textContent = `${ms.toFixed(1)} ms / frame`;
}

function gotPrediction() {
  demo.predictions += 1;
  if (demo.firstPredictionAt === null) demo.firstPredictionAt = performance.now();
}

async function showScores(pred, truth) {
  if (!pred || !truth || truth.length < 2) return;
  const n = Math.min(pred.length, truth.length);
  const s = await call('score', { pred: pred.slice(0, n), truth: truth.slice(0, n) });
  $('stat-scores').textContent = `${s.ade.toFixed(1)} / ${s.fde.toFixed(1)} / ${s.frechet.toFixed(1)} px`;
}

async function baseline(observed, width, height, n) {
  if (n <= 0 || observed.length < 2) return null;
  const r = await call('extrapolate', { method: $('baseline').value, observed, width, height, n });
  return r.path;
}

// --- the synthetic clip ---------------------------------------------------------------

const clipFrames = [];
let clipRun = 0;

function startRenderers(nFrames) {
  const n = Math.max(1, Math.min(3, (navigator.hardwareConcurrency || 2) - 1));
  for (let k = 0; k < n; k++) {
    const frames = [];
    for (let t = k; t < nFrames; t += n) frames.push(t);
    const r = new Worker('render-worker.js', { type: 'module' });
    r.onmessage = async (e) => {
      if (!e.data.ok) return fail(e.data.message);
      clipFrames[e.data.t] = await createImageBitmap(e.data.blob);
    };
    r.postMessage({ frames });
  }
}

// Draws clip frame t with its paths; streams frame t into the model while it is observed.
async function clipFrame(t, run) {
  const c = demo.clip;
  const nObs = c.nObs;
  const last = Math.min(t, nObs - 1);
  let result = c.frozen;
  if (t < nObs || !c.frozen) {
    result = await call('clipStep', { t: last, nPred: c.nFrames - 1 - last });
    latency(result.ms);
    gotPrediction();
    if (last === nObs - 1) c.frozen = result;
  }
  if (run !== clipRun) return;
  const xy = c.labels.xy;
  const start = slice(xy, last, last + 1);
  const observed = slice(xy, 0, last + 1);
  const n = c.nFrames - 1 - last;
  const base = await baseline(observed, c.width, c.height, n);
  if (run !== clipRun) return;
  if (clipFrames[t]) ctx.drawImage(clipFrames[t], 0, 0);
  else {
    ctx.fillStyle = '#333';
    ctx.fillRect(0, 0, view.width, view.height);
  }
  drawPaths({
    observed,
    truth: slice(xy, last, c.nFrames),
    prediction: result.positions ? withStart(start, result.positions) : null,
    baseline: base ? withStart(start, base) : null,
  });
  frameShown(t);
  if (result.positions) await showScores(result.positions, slice(xy, last + 1, c.nFrames));
}

async function playClip() {
  const run = ++clipRun;
  demo.mode = 'clip';
  const c = demo.clip;
  view.width = c.width;
  view.height = c.height;
  c.nObs = (await call('observedFrames', { isKeyframe: c.labels.isKeyframe, setting: $('setting').value })).nObs;
  c.frozen = null;
  await call('reset');
  // The first frame at once (its prediction needs only the model and one crop) ...
  await clipFrame(0, run);
  // ... then real time once the frames are rendered: frame t at t / fps seconds.
  while (run === clipRun) {
    const ready = clipFrames.filter(Boolean).length;
    if (ready < c.nFrames) {
      status(`rendering the clip: ${ready}/${c.nFrames} frames`);
      await new Promise((r) => setTimeout(r, 100));
      continue;
    }
    status(`playing the synthetic clip (${$('setting').value}: ${c.nObs} observed frames)`);
    const t0 = performance.now();
    c.frozen = null;
    await call('reset');
    let t = 0;
    while (run === clipRun && t < c.nFrames) {
      await clipFrame(t, run);
      // Tests hold the picture still to inspect it.
      while (demo.paused && run === clipRun) await new Promise((r) => setTimeout(r, 50));
      const due = t0 + ((t + 1) * 1000) / c.fps;
      const wait = due - performance.now();
      if (wait > 0) await new Promise((r) => setTimeout(r, wait));
      // Behind schedule: skip to the frame that is due (the model still sees every frame).
      t = Math.max(t + 1, Math.floor(((performance.now() - t0) * c.fps) / 1000));
    }
    await new Promise((r) => setTimeout(r, 600));
  }
}

// --- a user's video ---------------------------------------------------------------------

const clicks = new Map(); // frame index -> [x, y]
let videoLabels = null; // from a labels file
const vid = { fps: 30, nFrames: 0, frame: 0 };

function seek(frame) {
  return new Promise((resolve) => {
    video.addEventListener('seeked', resolve, { once: true });
    video.currentTime = (frame + 0.5) / vid.fps;
  });
}

async function showVideoFrame(frame) {
  vid.frame = frame;
  await seek(frame);
  ctx.drawImage(video, 0, 0, view.width, view.height);
  $('frame-no').textContent = String(frame);
  const pts = [...clicks.entries()].sort((a, b) => a[0] - b[0]);
  if (pts.length) drawPath(ctx, new Float64Array(pts.flatMap(([, p]) => p)), 'observed', lineWidth());
  frameShown(frame);
}

function listKeyframes() {
  const ks = [...clicks.keys()].sort((a, b) => a - b);
  $('keyframes').textContent = videoLabels ? `labels file (${videoLabels.frames.length} frames)` : ks.length ? ks.join(', ') : 'none';
}

async function openVideo(src) {
  clipRun++;
  demo.mode = 'video';
  demo.videoDone = false;
  document.querySelector('input[name=source][value=video]').checked = true;
  $('video-controls').hidden = false;
  video.srcObject = null;
  video.src = src;
  await new Promise((resolve, reject) => {
    video.onloadeddata = resolve;
    video.onerror = () => reject(new Error('the browser cannot decode this video'));
  });
  view.width = video.videoWidth;
  view.height = video.videoHeight;
  vid.fps = Number($('fps').value) || 30;
  vid.nFrames = Math.max(1, Math.floor(video.duration * vid.fps));
  $('frame').max = String(vid.nFrames - 1);
  $('frame').value = '0';
  clicks.clear();
  videoLabels = null;
  listKeyframes();
  await showVideoFrame(0);
  status(`video ${view.width}x${view.height}, ${vid.nFrames} frames: click the needle tip on keyframes`);
}

// What the model reads of the frame on the canvas: the crop window around the integer
// tip pixel (outside the canvas, getImageData gives transparent black: a crop's 0).
function tipWindow(x, y) {
  const [px, py] = tipPixel(view.width, view.height, x, y);
  const s = demo.model.cropSize;
  const img = ctx.getImageData(px - s / 2, py - s / 2, s, s);
  return { window: img.data.buffer, width: view.width, height: view.height, x: px, y: py };
}

async function predictVideo() {
  const run = ++clipRun;
  demo.videoDone = false;
  let labels = videoLabels;
  if (!labels) {
    const ks = [...clicks.entries()].sort((a, b) => a[0] - b[0]);
    const frames = new Uint32Array(ks.map(([f]) => f));
    const xy = new Float64Array(ks.flatMap(([, p]) => p));
    labels = (await call('densify', { frames, xy, width: view.width, height: view.height })).labels;
  }
  const nObs = (await call('observedFrames', { isKeyframe: labels.isKeyframe, setting: $('setting').value })).nObs;
  await call('reset');
  const n = labels.frames.length;
  let frozen = null;
  for (let i = 0; i < n && run === clipRun; i++) {
    await seek(labels.frames[i]);
    ctx.drawImage(video, 0, 0, view.width, view.height);
    const last = Math.min(i, nObs - 1);
    if (i < nObs) {
      const w = tipWindow(labels.xy[2 * i], labels.xy[2 * i + 1]);
      const r = await call('pushWindow', { ...w, confidence: labels.confidence[i], nPred: n - 1 - i }, [w.window]);
      latency(r.ms);
      if (r.positions) gotPrediction();
      frozen = r;
    }
    const xy = labels.xy;
    const start = slice(xy, last, last + 1);
    const observed = slice(xy, 0, last + 1);
    const base = await baseline(observed, view.width, view.height, n - 1 - last);
    ctx.drawImage(video, 0, 0, view.width, view.height);
    drawPaths({
      observed,
      truth: slice(xy, last, n),
      prediction: frozen && frozen.positions ? withStart(start, frozen.positions) : null,
      baseline: base ? withStart(start, base) : null,
    });
    frameShown(labels.frames[i]);
    if (frozen && frozen.positions && i === nObs - 1) await showScores(frozen.positions, slice(xy, nObs, n));
  }
  demo.videoDone = true;
  status(`video: predicted ${n - nObs} frames from ${nObs} observed (${$('setting').value})`);
}

// --- a live MediaStream (camera, capture card) -----------------------------------------

const live = { tip: null, clickedAt: -1, busy: false, horizon: 30, points: [] };

async function useStream(stream) {
  const run = ++clipRun;
  demo.mode = 'live';
  document.querySelector('input[name=source][value=live]').checked = true;
  $('video-controls').hidden = true;
  video.src = '';
  video.srcObject = stream;
  await video.play();
  view.width = video.videoWidth || 640;
  view.height = video.videoHeight || 480;
  live.tip = null;
  live.points = [];
  await call('reset');
  status('live: click the needle tip; every new frame then goes to the model with your latest click');
  let frame = 0;
  let capacity = demo.model.capacity;
  const tick = async () => {
    if (run !== clipRun) return;
    if (video.videoWidth && (video.videoWidth !== view.width || video.videoHeight !== view.height)) {
      view.width = video.videoWidth;
      view.height = video.videoHeight;
      live.points = [];
      await call('reset');
    }
    if (live.tip && !live.busy && !demo.paused) {
      live.busy = true;
      if (live.points.length >= capacity) {
        live.points = [];
        await call('reset');
      }
      ctx.drawImage(video, 0, 0, view.width, view.height);
      const confidence = live.clickedAt === frame - 1 ? 1.0 : 0.45;
      try {
        const w = tipWindow(live.tip[0], live.tip[1]);
        const r = await call('pushWindow', { ...w, confidence, nPred: live.horizon }, [w.window]);
        live.points.push([Math.round(live.tip[0]), Math.round(live.tip[1])]);
        demo.live.pushed += 1;
        latency(r.ms);
        gotPrediction();
        live.last = r;
      } catch (err) {
        fail(err);
      }
      live.busy = false;
    }
    // Everything asynchronous first, then the frame and its paths in one go.
    const paths = { observed: new Float64Array(live.points.flat()) };
    if (live.last && live.last.positions && live.points.length) {
      const start = new Float64Array(live.points[live.points.length - 1]);
      paths.prediction = withStart(start, live.last.positions);
      const base = await baseline(paths.observed, view.width, view.height, live.horizon);
      if (base) paths.baseline = withStart(start, base);
    }
    if (run !== clipRun) return;
    ctx.drawImage(video, 0, 0, view.width, view.height);
    drawPaths(paths);
    frameShown(frame);
    frame += 1;
    if (video.requestVideoFrameCallback) video.requestVideoFrameCallback(() => tick());
    else requestAnimationFrame(() => tick());
  };
  tick();
}
demo.useStream = (stream) => useStream(stream).catch(fail);

// --- input ------------------------------------------------------------------------------

function canvasPoint(e) {
  const r = view.getBoundingClientRect();
  return [((e.clientX - r.left) * view.width) / r.width, ((e.clientY - r.top) * view.height) / r.height];
}

view.addEventListener('click', (e) => {
  const p = canvasPoint(e);
  if (demo.mode === 'video') {
    videoLabels = null;
    clicks.set(vid.frame, p);
    listKeyframes();
    showVideoFrame(vid.frame).catch(fail);
  } else if (demo.mode === 'live') {
    live.tip = p;
    live.clickedAt = demo.shownFrame;
  }
});

$('frame').addEventListener('input', () => {
  showVideoFrame(Number($('frame').value)).catch(fail);
});
$('fps').addEventListener('change', () => {
  vid.fps = Number($('fps').value) || 30;
});
$('predict').addEventListener('click', () => predictVideo().catch(fail));
$('clear').addEventListener('click', () => {
  clicks.clear();
  videoLabels = null;
  listKeyframes();
  showVideoFrame(vid.frame).catch(fail);
});
$('file').addEventListener('change', () => {
  const f = $('file').files[0];
  if (f) openVideo(URL.createObjectURL(f)).catch(fail);
});
$('labels').addEventListener('change', async () => {
  try {
    const text = await $('labels').files[0].text();
    videoLabels = (await call('parseLabels', { text, width: view.width, height: view.height })).labels;
    listKeyframes();
  } catch (err) {
    fail(err);
  }
});
$('bundle').addEventListener('change', async () => {
  try {
    const files = Object.fromEntries(
      await Promise.all([...$('bundle').files].map(async (f) => [f.name, new Uint8Array(await f.arrayBuffer())])),
    );
    const need = ['model.json', 'weights.safetensors', 'encoder.onnx', 'policy.onnx'];
    const missing = need.filter((n) => !files[n]);
    if (missing.length) throw new Error(`bundle: choose all four files (missing ${missing.join(', ')})`);
    // A kinematic-guided bundle also has kinematic.safetensors (the model refuses to load
    // without it, naming the file).
    const r = await call('loadBundle', {
      manifest: files['model.json'], weights: files['weights.safetensors'],
      encoder: files['encoder.onnx'], policy: files['policy.onnx'],
      kinematic: files['kinematic.safetensors'],
    });
    showModel(r.model);
    if (demo.mode === 'clip') playClip().catch(fail);
  } catch (err) {
    fail(err);
  }
});
$('camera').addEventListener('click', async () => {
  try {
    useStream(await navigator.mediaDevices.getUserMedia({ video: true })).catch(fail);
  } catch (err) {
    fail(err);
  }
});
for (const r of document.querySelectorAll('input[name=source]')) {
  r.addEventListener('change', () => {
    if (r.value === 'clip' && r.checked) playClip().catch(fail);
    if (r.value === 'video' && r.checked) $('file').click();
  });
}
$('setting').addEventListener('change', () => {
  if (demo.mode === 'clip') playClip().catch(fail);
});
// A live stream redraws every frame; a video's last picture and the clip's shown frame
// (which stays while the clip is held) are redrawn here.
for (const k of toggles) {
  $(`show-${k}`).addEventListener('change', () => {
    if (!demo.lastPaths) return;
    if (demo.mode === 'video') ctx.drawImage(video, 0, 0, view.width, view.height);
    else if (demo.mode === 'clip' && clipFrames[demo.shownFrame]) ctx.drawImage(clipFrames[demo.shownFrame], 0, 0);
    else return;
    drawPaths(demo.lastPaths);
  });
}

const stage = $('stage');
stage.addEventListener('dragover', (e) => {
  e.preventDefault();
  $('drop').classList.add('active');
});
stage.addEventListener('dragleave', () => $('drop').classList.remove('active'));
stage.addEventListener('drop', (e) => {
  e.preventDefault();
  $('drop').classList.remove('active');
  const f = e.dataTransfer.files[0];
  if (f) openVideo(URL.createObjectURL(f)).catch(fail);
});

function showModel(m) {
  demo.model = m;
  $('model').textContent = `${m.name} (${m.guidanceMode}, ${m.setting}, ${m.extrapolator}, crop ${m.cropSize})`;
}

// --- start --------------------------------------------------------------------------------

async function main() {
  const [, ready] = await Promise.all([init(), initReply]);
  showModel(ready.model);
  demo.clip = ready.clip;
  demo.simd128 = ready.simd128;
  demo.initMs = ready.initMs;
  demo.initParts = { ...ready.initParts, pageOrigin: performance.timeOrigin };
  // The renderers start after the first prediction, which they would slow down.
  playClip().catch(fail);
  while (demo.firstPredictionAt === null && demo.errors.length === 0) await new Promise((r) => setTimeout(r, 10));
  startRenderers(ready.clip.nFrames);
}
main().catch(fail);
