// End-to-end test of the teaching demo in Debian's Chromium (playwright-core), against
// web/ served on 127.0.0.1 by a static server started here, plus the bench page.
//
//   node tests/e2e.mjs [--native-bench FILE] [--report FILE] [--screenshot PNG]
//
// Checks: the synthetic clip plays, and the red path of its screenshot is the native
// prediction and scores its ADE; a test video made here with ffmpeg gets a prediction
// after clicking keyframes that heads along the video's tip path; a live MediaStream
// source followed by clicks gets one in the tip's direction; the console stays free of
// errors. Then the bench page, whose
// numbers (with the native ones from --native-bench) go to the report; timings are
// reported, never asserted.
import { spawnSync } from 'node:child_process';
import { createServer } from 'node:http';
import { mkdtempSync, readFileSync, statSync, writeFileSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { extname, join, normalize, dirname } from 'node:path';
import { fileURLToPath } from 'node:url';
import { chromium } from 'playwright-core';

const WEB = normalize(join(dirname(fileURLToPath(import.meta.url)), '..'));
const args = process.argv.slice(2);
const opt = (name) => {
  const i = args.indexOf(name);
  return i >= 0 ? args[i + 1] : null;
};

// The clip's prediction is read off a screenshot: the red stroke is what the picture loses
// when the prediction is toggled off (the same frame redrawn). It must lie on the native
// prediction of the same clip (tests/embedded-prediction.json, written and checked by
// `cargo test -p sutureformer --test predict predict_on_the_embedded_default`), and the
// per-frame points read from it must score the native ADE over every predicted frame
// (within 2 px) and beat holding still on that clip. A page built with a random-weight
// golden stand-in (name "golden-...") fails: the shipped page embeds the trained student.
// The video and the live stream have known tip paths (tipAt, liveTipAt): their red paths
// must head along them.

let failures = 0;
function check(ok, what) {
  console.log(`${ok ? 'ok  ' : 'FAIL'} ${what}`);
  if (!ok) failures += 1;
}

// --- a static server on 127.0.0.1 -------------------------------------------------------

const TYPES = {
  '.html': 'text/html', '.js': 'text/javascript', '.mjs': 'text/javascript', '.css': 'text/css',
  '.wasm': 'application/wasm', '.json': 'application/json', '.webm': 'video/webm', '.ts': 'text/plain',
};
const extra = new Map(); // url path -> file
const server = createServer((req, res) => {
  const path = decodeURIComponent(new URL(req.url, 'http://x').pathname);
  const file = extra.get(path) || normalize(join(WEB, path === '/' ? 'index.html' : path));
  if (!extra.has(path) && !file.startsWith(WEB)) {
    res.writeHead(403).end();
    return;
  }
  try {
    const body = readFileSync(file);
    res.writeHead(200, { 'content-type': TYPES[extname(file)] || 'application/octet-stream' });
    res.end(body);
  } catch {
    res.writeHead(404).end();
  }
});
await new Promise((r) => server.listen(0, '127.0.0.1', r));
const base = `http://127.0.0.1:${server.address().port}`;

// --- the test video: synthetic frames encoded by ffmpeg ----------------------------------

const VW = 320;
const VH = 240;
const VN = 48;
const tipAt = (t) => [60 + 4 * t, 190 - 5 * t + 0.06 * t * t];
function makeVideo(dir) {
  const frames = Buffer.alloc(VW * VH * 3 * VN);
  for (let t = 0; t < VN; t++) {
    const [tx, ty] = tipAt(t);
    for (let y = 0; y < VH; y++) {
      for (let x = 0; x < VW; x++) {
        const i = ((t * VH + y) * VW + x) * 3;
        const d2 = (x - tx) ** 2 + (y - ty) ** 2;
        const v = (x * 7 + y * 13) % 40;
        frames[i] = d2 < 25 ? 240 : 150 + v;
        frames[i + 1] = d2 < 25 ? 240 : 60 + v / 2;
        frames[i + 2] = d2 < 25 ? 230 : 70;
      }
    }
  }
  const out = join(dir, 'needle.webm');
  const r = spawnSync('ffmpeg', [
    '-loglevel', 'error', '-y', '-f', 'rawvideo', '-pix_fmt', 'rgb24', '-s', `${VW}x${VH}`, '-r', '30',
    '-i', '-', '-c:v', 'libvpx', '-b:v', '4M', '-pix_fmt', 'yuv420p', '-auto-alt-ref', '0', out,
  ], { input: frames });
  if (r.status !== 0) throw new Error(`ffmpeg failed: ${r.stderr}`);
  return out;
}

// --- pixels of a screenshot, decoded by the browser -------------------------------------

async function screenshotPixels(page) {
  const canvas = page.locator('#view');
  const png = await canvas.screenshot();
  const size = await page.evaluate(() => ({ w: document.getElementById('view').width, h: document.getElementById('view').height }));
  const decoder = await page.context().newPage();
  const pixels = await decoder.evaluate(async (b64) => {
    const blob = await (await fetch(`data:image/png;base64,${b64}`)).blob();
    const bmp = await createImageBitmap(blob);
    const c = new OffscreenCanvas(bmp.width, bmp.height);
    const x = c.getContext('2d');
    x.drawImage(bmp, 0, 0);
    return { w: bmp.width, h: bmp.height, data: Array.from(x.getImageData(0, 0, bmp.width, bmp.height).data) };
  }, png.toString('base64'));
  await decoder.close();
  // Screenshot pixel (sx, sy) shows canvas pixel (sx * W / w, sy * H / h).
  return { ...pixels, scale: size.w / pixels.w, canvas: size };
}

// Screenshot pixels within `tol` of `rgb`, in canvas coordinates.
function pixelsOf(shot, rgb, tol = 40) {
  const out = [];
  for (let y = 0; y < shot.h; y++) {
    for (let x = 0; x < shot.w; x++) {
      const i = (y * shot.w + x) * 4;
      const d = Math.abs(shot.data[i] - rgb[0]) + Math.abs(shot.data[i + 1] - rgb[1]) + Math.abs(shot.data[i + 2] - rgb[2]);
      if (d <= tol) out.push([x * shot.scale, y * shot.scale]);
    }
  }
  return out;
}

const RED = [235, 40, 40];
const GREEN = [40, 220, 60];
const nearest = (pts, p) => Math.min(...pts.map(([x, y]) => Math.hypot(x - p[0], y - p[1])));
const dist = (a, b) => Math.hypot(a[0] - b[0], a[1] - b[1]);
const mean = (v) => v.reduce((a, b) => a + b, 0) / v.length;

// The pixels (canvas coordinates) that path `kind` adds to the picture: `rgb` in a
// screenshot with it shown, and changed in one of the same picture with it toggled off.
// The page must hold the picture still (`__demo.paused`; a live stream redraws every
// frame, so there only the path's own colour counts).
async function strokePixels(page, kind, rgb) {
  const shown = await screenshotPixels(page);
  await page.uncheck(`#show-${kind}`);
  await page.waitForTimeout(300);
  const hidden = await screenshotPixels(page);
  await page.check(`#show-${kind}`);
  await page.waitForTimeout(300);
  const pts = [];
  for (let y = 0; y < shown.h; y++) {
    for (let x = 0; x < shown.w; x++) {
      const i = (y * shown.w + x) * 4;
      const a = shown.data;
      const b = hidden.data;
      const like = Math.abs(a[i] - rgb[0]) + Math.abs(a[i + 1] - rgb[1]) + Math.abs(a[i + 2] - rgb[2]) <= 40;
      const changed = Math.abs(a[i] - b[i]) + Math.abs(a[i + 1] - b[i + 1]) + Math.abs(a[i + 2] - b[i + 2]) > 30;
      if (like && changed) pts.push([(x + 0.5) * shown.scale, (y + 0.5) * shown.scale]);
    }
  }
  return { pts, scale: shown.scale };
}

// Distance from p to the polyline through `line` (points [x, y]).
function toPolyline(p, line) {
  let best = Infinity;
  for (let i = 0; i + 1 < line.length; i++) {
    const [a, b] = [line[i], line[i + 1]];
    const d = [b[0] - a[0], b[1] - a[1]];
    const l2 = d[0] * d[0] + d[1] * d[1];
    const u = l2 > 0 ? Math.max(0, Math.min(1, ((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / l2)) : 0;
    best = Math.min(best, dist(p, [a[0] + u * d[0], a[1] + u * d[1]]));
  }
  return line.length === 1 ? dist(p, line[0]) : best;
}

// The stroke pixel farthest from `start`: where the drawn path ends (its end dot).
const farthest = (pts, start) => pts.reduce((b, p) => (dist(p, start) > dist(b, start) ? p : b), start);

// The committed native prediction on the embedded clip.
const NATIVE = JSON.parse(readFileSync(join(WEB, 'tests', 'embedded-prediction.json'), 'utf8'));
const xyOf = (pts) => pts.map((p) => [p.x, p.y]);

// --- the run ---------------------------------------------------------------------------

const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
  args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
    '--disable-background-networking', '--disable-component-update', '--disable-sync', '--autoplay-policy=no-user-gesture-required'],
});
const report = {};
const consoleErrors = [];
try {
  const context = await browser.newContext({ viewport: { width: 1400, height: 1000 } });
  const page = await context.newPage();
  page.on('console', (m) => m.type() === 'error' && consoleErrors.push(m.text()));
  page.on('pageerror', (e) => consoleErrors.push(String(e)));

  // 1. The synthetic clip.
  await page.goto(`${base}/index.html`);
  await page.waitForFunction(() => window.__demo && window.__demo.firstPredictionAt !== null, null, { timeout: 60000 });
  report.first_prediction_ms = await page.evaluate(() => window.__demo.firstPredictionAt);
  report.worker_init_ms = await page.evaluate(() => window.__demo.initMs);
  console.log(JSON.stringify(await page.evaluate(() => window.__demo.initParts)));
  console.log(`first prediction ${report.first_prediction_ms.toFixed(0)} ms after navigation (worker init ${report.worker_init_ms.toFixed(0)} ms)`);
  const model = await page.evaluate(() => window.__demo.model);
  const trained = !model.name.startsWith('golden-');
  check(await page.evaluate(() => window.__demo.simd128), 'the page runs the SIMD128 build');
  await page.waitForFunction(() => document.getElementById('status').textContent.startsWith('playing'), null, { timeout: 300000 });
  const shown0 = await page.evaluate(() => window.__demo.framesShown);
  const frameA = await page.evaluate(() => window.__demo.shownFrame);
  await page.waitForTimeout(1500);
  const frameB = await page.evaluate(() => window.__demo.shownFrame);
  const shown1 = await page.evaluate(() => window.__demo.framesShown);
  check(shown1 - shown0 >= 10 && frameB !== frameA, `the clip plays (${shown1 - shown0} frames in 1.5 s, frame ${frameA} -> ${frameB})`);
  report.clip_fps = await page.evaluate(() => Number(document.getElementById('stat-fps').textContent));
  check(/ms \/ frame/.test(await page.textContent('#stat-latency')), 'per-frame latency is shown');
  // Hold a frame after the split (the prediction frozen), then read its pixels.
  const clip = await page.evaluate(() => ({ nObs: window.__demo.clip.nObs, n: window.__demo.clip.nFrames, w: window.__demo.clip.width, h: window.__demo.clip.height }));
  await page.waitForFunction((nObs) => window.__demo.shownFrame >= nObs + 2, clip.nObs, { timeout: 60000 });
  await page.evaluate(() => { window.__demo.paused = true; });
  await page.waitForTimeout(300);
  const paths = await page.evaluate(() => {
    const p = window.__demo.lastPaths;
    return { observed: Array.from(p.observed), truth: Array.from(p.truth), prediction: Array.from(p.prediction),
      baseline: Array.from(p.baseline || []) };
  });
  const shotFile = opt('--screenshot');
  if (shotFile) await page.screenshot({ path: shotFile });
  const shot = await screenshotPixels(page);
  check(pixelsOf(shot, GREEN).length > 20, 'the green truth is drawn');
  check(trained, `the page embeds the trained student (${model.name}), not a golden stand-in`);
  check(model.name === NATIVE.model && clip.n === NATIVE.clip.frames && clip.nObs === NATIVE.observed.length,
    `the page's model and clip are those of tests/embedded-prediction.json (${model.name}, ${clip.n} frames, ${clip.nObs} observed)`);
  const inside = paths.prediction.every((v, i) => v >= 0 && v <= (i % 2 === 0 ? clip.w - 1 : clip.h - 1));
  check(inside, 'every predicted point lies inside the frame');
  check(paths.prediction.length / 2 === clip.n - clip.nObs + 1, 'one predicted point per frame after the split');
  // The red stroke, from pixels only.
  const red = await strokePixels(page, 'prediction', RED);
  const lw = Math.max(2, clip.w / 300); // the page's line width; the end dot has radius 1.5 lw
  const lastObs = xyOf(NATIVE.observed).at(-1);
  const nativePred = xyOf(NATIVE.predicted);
  const truth = xyOf(NATIVE.truth);
  check(red.pts.length > 20, `the red prediction is drawn (${red.pts.length} pixels of stroke)`);
  if (red.pts.length > 20) {
    const line = [lastObs, ...nativePred];
    const off = Math.max(...red.pts.map((p) => toPolyline(p, line)));
    check(off <= 1.5 * lw + 2 * red.scale, `every red pixel lies on the native prediction (farthest ${off.toFixed(1)} px, bound ${(1.5 * lw + 2 * red.scale).toFixed(1)})`);
    // Each predicted frame's point as the screenshot shows it: the stroke pixel nearest
    // the native point of that frame, which must be on the stroke.
    const read = nativePred.map((p) => red.pts.reduce((b, q) => (dist(q, p) < dist(b, p) ? q : b)));
    const miss = Math.max(...read.map((q, k) => dist(q, nativePred[k])));
    check(miss <= red.scale + 1, `every native predicted point is on the red stroke (worst ${miss.toFixed(2)} px)`);
    const pixelAde = mean(read.map((q, k) => dist(q, truth[k])));
    const nativeAde = mean(nativePred.map((p, k) => dist(p, truth[k])));
    const holdAde = mean(truth.map((t) => dist(lastObs, t)));
    report.clip_pixel_ade_px = pixelAde;
    report.clip_native_ade_px = nativeAde;
    report.clip_hold_ade_px = holdAde;
    const ades = `screenshot ${pixelAde.toFixed(2)} px, native ${nativeAde.toFixed(2)} px, holding still ${holdAde.toFixed(2)} px`;
    check(Math.abs(pixelAde - nativeAde) <= 2, `the red path's ADE over all ${truth.length} predicted frames is the native one (${ades})`);
    check(pixelAde < holdAde, `the red path beats holding still on the clip (${ades})`);
    check(nearest(red.pts, lastObs) <= lw, `the red path starts at the last observed point (${nearest(red.pts, lastObs).toFixed(1)} px)`);
  }
  // Toggling the path off removes its colour along it (the same frame redrawn).
  const hiddenAlong = await (async () => {
    await page.uncheck('#show-prediction');
    await page.waitForTimeout(300);
    const s2 = await screenshotPixels(page);
    return pixelsOf(s2, RED).filter((p) => toPolyline(p, [lastObs, ...nativePred]) <= lw / 2).length;
  })();
  const shownAlong = pixelsOf(shot, RED).filter((p) => toPolyline(p, [lastObs, ...nativePred]) <= lw / 2).length;
  check(shownAlong > 20 && hiddenAlong < shownAlong / 10,
    `the prediction toggle hides the red path (${shownAlong} red pixels along it shown, ${hiddenAlong} hidden)`);
  await page.check('#show-prediction');
  await page.evaluate(() => { window.__demo.paused = false; });

  // 2. A video file with clicked keyframes.
  const dir = mkdtempSync(join(tmpdir(), 'sutureformer-e2e-'));
  const videoFile = makeVideo(dir);
  await page.setInputFiles('#file', videoFile);
  await page.waitForFunction(() => document.getElementById('status').textContent.includes('click the needle tip'), null, { timeout: 30000 });
  const keyframes = [0, 8, 16, 24, 32, 40];
  for (const f of keyframes) {
    await page.$eval('#frame', (el, v) => { el.value = String(v); el.dispatchEvent(new Event('input')); }, f);
    await page.waitForFunction((v) => window.__demo.shownFrame === v, f);
    const box = await page.locator('#view').boundingBox();
    const [x, y] = tipAt(f);
    await page.mouse.click(box.x + ((x + 0.5) * box.width) / VW, box.y + ((y + 0.5) * box.height) / VH);
    await page.waitForTimeout(100);
  }
  check((await page.textContent('#keyframes')) === keyframes.join(', '), 'the clicked keyframes are listed');
  await page.selectOption('#setting', 'kf3');
  const before = await page.evaluate(() => window.__demo.predictions);
  await page.click('#predict');
  await page.waitForFunction(() => window.__demo.videoDone, null, { timeout: 120000 });
  const vpaths = await page.evaluate(() => {
    const p = window.__demo.lastPaths;
    return { observed: Array.from(p.observed), prediction: p.prediction ? Array.from(p.prediction) : [] };
  });
  check((await page.evaluate(() => window.__demo.predictions)) - before === 17, 'the video streams 17 observed frames (kf3: keyframes at 0, 8, 16) with a prediction each');
  check(vpaths.prediction.length / 2 === 41 - 17 + 1, 'the video gets a prediction for every frame after the split');
  const vshot = await screenshotPixels(page);
  check(pixelsOf(vshot, RED).length > 10, 'the video shows the red prediction');
  const kf16 = tipAt(16);
  const obs16 = vpaths.observed.slice(-2);
  check(Math.hypot(obs16[0] - kf16[0], obs16[1] - kf16[1]) <= 2, 'the last observed point is the clicked tip of keyframe 16');
  // From pixels: the red path heads along the video's tip path (frames 17..40 predicted).
  const vred = await strokePixels(page, 'prediction', RED);
  const vTruth = Array.from({ length: 24 }, (_, i) => tipAt(17 + i));
  if (vred.pts.length > 10) {
    const vEnd = farthest(vred.pts, kf16);
    const cover = mean(vTruth.map((t) => nearest(vred.pts, t)));
    const hold = mean(vTruth.map((t) => dist(kf16, t)));
    report.video_path_to_tip_px = cover;
    report.video_hold_to_tip_px = hold;
    check(dist(vEnd, tipAt(40)) < dist(kf16, tipAt(40)) && cover < hold,
      `the video's red path heads along the tip path: ends ${dist(vEnd, tipAt(40)).toFixed(1)} px from the tip at frame 40 (holding still: ${dist(kf16, tipAt(40)).toFixed(1)}); the tip's future points are ${cover.toFixed(1)} px from it on average (from the held point: ${hold.toFixed(1)})`);
  } else check(false, `the video's red path is drawn (${vred.pts.length} pixels of stroke)`);

  // 2b. The same video with a labels file in the reference format instead of clicks.
  const labelsFile = join(dir, 'needle_labels.json');
  const entries = [];
  for (let f = 4; f <= 36; f++) {
    const [x, y] = tipAt(f);
    const key = (f - 4) % 8 === 0;
    entries.push({ frame_file: `${String(f).padStart(6, '0')}.png`, frame_index: f, pos_x: Math.round(x), pos_y: Math.round(y), is_keyframe: key, confidence: key ? 1.0 : 0.7 });
  }
  writeFileSync(labelsFile, JSON.stringify({ width: VW, height: VH, labels: entries }));
  await page.setInputFiles('#labels', labelsFile);
  await page.waitForFunction(() => document.getElementById('keyframes').textContent.startsWith('labels file'));
  const beforeLabels = await page.evaluate(() => window.__demo.predictions);
  await page.click('#predict');
  await page.waitForFunction(() => window.__demo.videoDone, null, { timeout: 120000 });
  const lp = await page.evaluate(() => Array.from(window.__demo.lastPaths.prediction || []));
  // kf3 on keyframes 4, 12, 20, 28, 36: frames 4..=20 observed (17), 16 predicted.
  check((await page.evaluate(() => window.__demo.predictions)) - beforeLabels === 17 && lp.length / 2 === 17,
    'a labels file in the reference format drives the prediction');

  // 3. A live MediaStream (as from a camera or a capture card): a bright tip moving at a
  // known velocity (+40, -20 px/s at 30 frames a second), which the test follows with
  // clicks as a user (or a tracker) would. The tip moves one frame's step at a time, and the
  // test lets exactly one frame go to the model after each click (demo.paused), so the
  // observed path is the same straight line whatever the machine's load (moving the tip in
  // wall-clock time made the pushes, and so the prediction, depend on how busy it was).
  await page.evaluate(() => {
    const c = document.createElement('canvas');
    c.width = 320;
    c.height = 240;
    const x = c.getContext('2d');
    window.__liveStep = 0;
    window.__liveTip = () => {
      const s = window.__liveStep / 30;
      return [70 + 40 * s, 170 - 20 * s];
    };
    window.__demo.paused = true;
    const draw = () => {
      x.fillStyle = '#a04050';
      x.fillRect(0, 0, 320, 240);
      x.fillStyle = '#f0f0e0';
      x.beginPath();
      const [tx, ty] = window.__liveTip();
      x.arc(tx, ty, 5, 0, 2 * Math.PI);
      x.fill();
      requestAnimationFrame(draw);
    };
    draw();
    window.__demo.useStream(c.captureStream(30));
  });
  await page.waitForFunction(() => document.getElementById('status').textContent.startsWith('live'), null, { timeout: 30000 });
  const lbox = await page.locator('#view').boundingBox();
  const lsize = await page.evaluate(() => [document.getElementById('view').width, document.getElementById('view').height]);
  const clickTip = async () => {
    const [x, y] = await page.evaluate(() => window.__liveTip());
    await page.mouse.click(lbox.x + (x * lbox.width) / lsize[0], lbox.y + (y * lbox.height) / lsize[1]);
  };
  for (let i = 0; i < 20; i++) {
    // The next frame's tip, drawn (two animation frames), clicked, then one push.
    await page.evaluate(() => new Promise((r) => {
      window.__liveStep += 1;
      requestAnimationFrame(() => requestAnimationFrame(r));
    }));
    await clickTip();
    await page.evaluate(() => new Promise((resolve, reject) => {
      const pushed = window.__demo.live.pushed;
      const t0 = performance.now();
      window.__demo.paused = false;
      const poll = () => {
        if (window.__demo.live.pushed > pushed) {
          window.__demo.paused = true;
          resolve();
        } else if (performance.now() - t0 > 20000) {
          window.__demo.paused = true;
          reject(new Error('no live frame reached the model within 20 s of a click'));
        } else setTimeout(poll, 0);
      };
      poll();
    }));
  }
  await page.waitForTimeout(300);
  const lpaths = await page.evaluate(() => {
    const p = window.__demo.lastPaths;
    return { prediction: p.prediction ? p.prediction.length : 0, observed: Array.from(p.observed) };
  });
  check(lpaths.prediction === 2 * 31, 'the live stream gets a 30-frame prediction');
  // From pixels: the red path leaves the last clicked point in the tip's direction of
  // motion (+40, -20 px/s), not elsewhere.
  const lred = await strokePixels(page, 'prediction', RED);
  const lStart = lpaths.observed.slice(-2);
  if (lred.pts.length > 10) {
    const lEnd = farthest(lred.pts, lStart);
    const d = [lEnd[0] - lStart[0], lEnd[1] - lStart[1]];
    const cos = (d[0] * 40 - d[1] * 20) / (Math.hypot(...d) * Math.hypot(40, 20));
    report.live_direction_cos = cos;
    check(Math.hypot(...d) > 4 && cos > 0.7,
      `the live red path heads the tip's way (${Math.hypot(...d).toFixed(1)} px, cosine ${cos.toFixed(2)} with its velocity)`);
  } else check(false, `the live view shows the red prediction (${lred.pts.length} pixels of stroke)`);

  const pageErrors = await page.evaluate(() => window.__demo.errors);
  check(pageErrors.length === 0, `the page reported no errors${pageErrors.length ? `: ${pageErrors.join('; ')}` : ''}`);
  await page.close();

  // 4. The bench page.
  const bench = await context.newPage();
  bench.on('console', (m) => m.type() === 'error' && consoleErrors.push(m.text()));
  bench.on('pageerror', (e) => consoleErrors.push(String(e)));
  await bench.goto(`${base}/bench.html`);
  await bench.waitForFunction(() => window.__bench, null, { timeout: 300000 });
  const b = await bench.evaluate(() => window.__bench);
  check(!b.error, `the bench ran${b.error ? `: ${b.error}` : ''}`);
  report.browser_ms_per_frame = b.ms_per_frame_median;
  report.browser_ms_per_frame_window = b.ms_per_frame_window_median;
  report.browser_ms_per_frame_mean = b.ms_per_frame_mean;
  report.browser_ms_per_frame_window_mean = b.ms_per_frame_window_mean;
  report.wasm_bytes = statSync(join(WEB, 'pkg', 'sutureformer_wasm_bg.wasm')).size;
  report.wasm_budget_ratio = report.wasm_bytes / 3e6;
  // The size budget is deterministic (same sources, same bytes), so it is asserted.
  check(report.wasm_bytes <= 3e6, `the .wasm is within its 3 MB budget (${report.wasm_bytes} B)`);
  report.first_prediction_budget_ratio = report.first_prediction_ms / 1000;
  const nativeFile = opt('--native-bench');
  if (nativeFile) {
    const n = JSON.parse(readFileSync(nativeFile, 'utf8'));
    report.native_ms_per_frame = n.ms_per_frame_median;
    report.latency_ratio = b.ms_per_frame_median / n.ms_per_frame_median;
    report.latency_ratio_window = b.ms_per_frame_window_median / n.ms_per_frame_median;
    report.latency_budget_ratio = report.latency_ratio / 2.5;
    // Means over the run: the browser's timer moves in 0.1 ms steps, a few per frame.
    report.native_ms_per_frame_mean = n.ms_per_frame.reduce((a, v) => a + v, 0) / n.ms_per_frame.length;
    report.latency_ratio_mean = b.ms_per_frame_mean / report.native_ms_per_frame_mean;
    report.latency_ratio_window_mean = b.ms_per_frame_window_mean / report.native_ms_per_frame_mean;
  }
  await bench.close();
} catch (err) {
  check(false, `the run finished (${err.stack || err})`);
} finally {
  await browser.close();
  server.close();
}
check(consoleErrors.length === 0, `the console has no errors${consoleErrors.length ? `:\n  ${consoleErrors.join('\n  ')}` : ''}`);
console.log(`budgets: ${JSON.stringify(report)}`);
const reportFile = opt('--report');
if (reportFile) writeFileSync(reportFile, `${JSON.stringify(report, null, 2)}\n`);
if (failures) {
  console.log(`${failures} check(s) failed`);
  process.exit(1);
}
console.log('all browser checks passed');
