// The browser bench's work (web/bench.html) under Node: frames of the embedded clip, each
// pushed into the embedded student as a whole RGBA frame and followed by a prediction, on
// the page's own wasm (web/pkg, the SIMD128 build), timed per frame. Prints one JSON
// object; with --native FILE (the output of `cargo run --release -p sutureformer-wasm
// --example bench_native`, the same work natively) it adds the ratio.
//
//   node web/tests/bench-node.mjs [--frames 24] [--predict 40] [--native FILE]
import { readFileSync } from 'node:fs';
import { dirname, join } from 'node:path';
import { fileURLToPath } from 'node:url';
import { initSync, Predictor, SynthClip, simd128 } from '../pkg/sutureformer_wasm.js';

const args = process.argv.slice(2);
const opt = (name, dflt) => {
  const i = args.indexOf(name);
  return i >= 0 ? args[i + 1] : dflt;
};
const frames = Number(opt('--frames', 24));
const nPred = Number(opt('--predict', 40));
const pkg = join(dirname(fileURLToPath(import.meta.url)), '..', 'pkg');
initSync({ module: readFileSync(join(pkg, 'sutureformer_wasm_bg.wasm')) });

const clip = SynthClip.embedded();
const labels = clip.labels();
const rgba = [];
for (let t = 0; t < frames; t++) rgba.push(clip.renderRgba(t));
const run = () => {
  const p = Predictor.embedded();
  const ms = [];
  for (let t = 0; t < frames; t++) {
    const t0 = performance.now();
    p.pushRgba(rgba[t], clip.width, clip.height, labels.xy[2 * t], labels.xy[2 * t + 1], labels.confidence[t]);
    p.predict(nPred).free();
    ms.push(performance.now() - t0);
  }
  p.free();
  return ms;
};
// Runs for two seconds before the one that counts, as the browser bench does (web/worker.js:
// V8 swaps its optimised code in only after its background compiles finish).
const warmUntil = performance.now() + 2000;
do run();
while (performance.now() < warmUntil);
const ms = run();
const median = (v) => [...v].sort((a, b) => a - b)[Math.floor(v.length / 2)];
const mean = (v) => v.reduce((a, x) => a + x, 0) / v.length;
const out = { frames, predict: nPred, simd128: simd128(), ms_per_frame_median: median(ms), ms_per_frame_mean: mean(ms), ms_per_frame: ms };
const nativeFile = opt('--native', null);
if (nativeFile) {
  const n = JSON.parse(readFileSync(nativeFile, 'utf8'));
  out.native_ms_per_frame_median = n.ms_per_frame_median;
  out.node_vs_native = out.ms_per_frame_median / n.ms_per_frame_median;
  out.node_vs_native_mean = out.ms_per_frame_mean / mean(n.ms_per_frame);
}
console.log(JSON.stringify(out));
