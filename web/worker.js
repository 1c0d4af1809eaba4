// The inference worker: owns the wasm predictor (the embedded student, or a bundle the
// user loads) and the embedded synthetic clip, so the page never blocks on the model.
// Messages are {id, type, ...}; every reply is {id, ok: true, ...} or {id, ok: false,
// message} (a wasm error is a JS exception carrying the Rust error's message).
import init, * as wasm from './pkg/sutureformer_wasm.js';

let predictor = null;
let clip = null;
let clipLabels = null;
// How long the bench repeats its runs before the one it reports (see `bench`).
const WARM_UP_MS = 2000;

function modelInfo() {
  return {
    name: predictor.name,
    guidanceMode: predictor.guidanceMode,
    setting: predictor.setting,
    extrapolator: predictor.extrapolator,
    cropSize: predictor.cropSize,
    obsStride: predictor.obsStride,
    capacity: predictor.capacity,
  };
}

function labelsObject(l) {
  return { frames: l.frames, xy: l.xy, confidence: l.confidence, isKeyframe: l.isKeyframe };
}

function predictAfterPush(nPred, t0) {
  const out = { length: predictor.length };
  if (nPred > 0) {
    const p = predictor.predict(nPred);
    out.positions = p.positions;
    out.goals = p.goals;
    p.free();
  }
  out.ms = performance.now() - t0;
  return out;
}

const handlers = {
  async init() {
    const t0 = performance.now();
    await init();
    const t1 = performance.now();
    predictor = wasm.Predictor.embedded();
    const t2 = performance.now();
    clip = wasm.SynthClip.embedded();
    clipLabels = clip.labels();
    const t3 = performance.now();
    return {
      simd128: wasm.simd128(),
      initMs: t3 - t0,
      initParts: { wasm: t1 - t0, predictor: t2 - t1, clip: t3 - t2, workerStartedAt: performance.timeOrigin },
      model: modelInfo(),
      clip: {
        width: clip.width,
        height: clip.height,
        nFrames: clip.nFrames,
        fps: clip.fps,
        labels: labelsObject(clipLabels),
        truth: clip.truth(),
      },
    };
  },
  loadBundle({ manifest, weights, encoder, policy, kinematic }) {
    const next = wasm.Predictor.fromBundle(manifest, weights, encoder, policy, kinematic);
    predictor.free();
    predictor = next;
    return { model: modelInfo() };
  },
  reset() {
    predictor.reset();
    return {};
  },
  // Streams clip frames up to `t` (from the window around each frame's label, rendered
  // alone: the same bytes as cutting it out of the full frame), then predicts `nPred`.
  clipStep({ t, nPred }) {
    const t0 = performance.now();
    if (t < predictor.length) predictor.reset();
    const s = predictor.cropSize;
    const xy = clipLabels.xy;
    const conf = clipLabels.confidence;
    while (predictor.length <= t) {
      const k = predictor.length;
      const x = xy[2 * k];
      const y = xy[2 * k + 1];
      const window = clip.renderWindow(k, x, y, s);
      predictor.pushWindow(window, clip.width, clip.height, x, y, conf[k]);
    }
    return predictAfterPush(nPred, t0);
  },
  // One frame of a user's video or live stream as the RGBA window around its integer
  // tip pixel (what the model reads of it), then a prediction.
  pushWindow({ window, width, height, x, y, confidence, nPred }) {
    const t0 = performance.now();
    predictor.pushRgbaWindow(new Uint8Array(window), width, height, x, y, confidence);
    return predictAfterPush(nPred, t0);
  },
  densify({ frames, xy, width, height }) {
    return { labels: labelsObject(wasm.densify(frames, xy, width, height)) };
  },
  parseLabels({ text, width, height }) {
    return { labels: labelsObject(wasm.parseLabels(new TextEncoder().encode(text), width, height)) };
  },
  observedFrames({ isKeyframe, setting }) {
    return { nObs: wasm.observedFrames(isKeyframe, setting) };
  },
  extrapolate({ method, observed, width, height, n }) {
    return { path: wasm.extrapolate(method, observed, width, height, n) };
  },
  score({ pred, truth }) {
    const s = wasm.score(pred, truth);
    const out = { ade: s.ade, fde: s.fde, frechet: s.frechet };
    s.free();
    return out;
  },
  // The bench: `frames` full RGBA frames of the clip pushed and predicted one by one.
  bench({ frames, nPred }) {
    const w = clip.width;
    const h = clip.height;
    const rgba = [];
    for (let t = 0; t < frames; t++) rgba.push(clip.renderRgba(t));
    // The window the page cuts out of a canvas for pushRgbaWindow (outside: 0).
    const s = predictor.cropSize;
    const windowAt = (t, x, y) => {
      const out = new Uint8Array(4 * s * s);
      for (let r = 0; r < s; r++) {
        const yy = y - s / 2 + r;
        if (yy < 0 || yy >= h) continue;
        for (let c = 0; c < s; c++) {
          const xx = x - s / 2 + c;
          if (xx < 0 || xx >= w) continue;
          out.set(rgba[t].subarray((yy * w + xx) * 4, (yy * w + xx) * 4 + 4), (r * s + c) * 4);
        }
      }
      return out;
    };
    const windows = [];
    for (let t = 0; t < frames; t++) windows.push(windowAt(t, clipLabels.xy[2 * t], clipLabels.xy[2 * t + 1]));
    // Each frame timed alone, and the whole run once: the browser's timer moves in 0.1 ms
    // steps (no cross-origin isolation), a frame's work is a few of them, so the run's
    // mean is the finer figure.
    const run = (push) => {
      const bench = wasm.Predictor.embedded();
      const ms = [];
      const start = performance.now();
      for (let t = 0; t < frames; t++) {
        const t0 = performance.now();
        push(bench, t, clipLabels.xy[2 * t], clipLabels.xy[2 * t + 1], clipLabels.confidence[t]);
        bench.predict(nPred).free();
        ms.push(performance.now() - t0);
      }
      const mean = (performance.now() - start) / frames;
      bench.free();
      return { ms, mean };
    };
    // Steady state, as a demo runs after its first seconds: V8 starts every function in
    // its baseline tier (Liftoff) and swaps in the optimised code (TurboFan) compiled in
    // the background, which for the largest kernels took longer than one run of 24
    // frames (Node: 0.87 ms a frame after one warm-up run, 0.52 after five, 0.51 after
    // twenty). So the runs repeat for two seconds before the one that counts; then each
    // path once more to warm it, and the next run counts.
    const full = (b, t, x, y, c) => b.pushRgba(rgba[t], w, h, x, y, c);
    const win = (b, t, x, y, c) => b.pushRgbaWindow(windows[t], w, h, x, y, c);
    const warmUntil = performance.now() + WARM_UP_MS;
    do run(full);
    while (performance.now() < warmUntil);
    const msFull = run(full);
    run(win);
    const msWindow = run(win);
    return { ms: msFull.ms, msWindow: msWindow.ms, meanMs: msFull.mean, meanMsWindow: msWindow.mean };
  },
};

self.onmessage = async (e) => {
  const { id, type, ...args } = e.data;
  try {
    const handler = handlers[type];
    if (!handler) throw new Error(`unknown request ${type}`);
    const result = await handler(args);
    self.postMessage({ id, ok: true, ...result });
  } catch (err) {
    self.postMessage({ id, ok: false, message: String(err && err.message ? err.message : err) });
  }
};
