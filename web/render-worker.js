// Renders full frames of the embedded synthetic clip for display (the model reads its
// own crops in worker.js) and hands them to the page as JPEG blobs: a clip is too slow
// to render at 30 frames per second, so the page plays it from these once they exist.
import init, { SynthClip } from './pkg/sutureformer_wasm.js';

self.onmessage = async (e) => {
  const { frames } = e.data;
  try {
    await init();
    const clip = SynthClip.embedded();
    const canvas = new OffscreenCanvas(clip.width, clip.height);
    const ctx = canvas.getContext('2d');
    for (const t of frames) {
      ctx.putImageData(clip.renderImageData(t), 0, 0);
      const blob = await canvas.convertToBlob({ type: 'image/jpeg', quality: 0.9 });
      self.postMessage({ ok: true, t, blob });
    }
    clip.free();
  } catch (err) {
    self.postMessage({ ok: false, message: String(err && err.message ? err.message : err) });
  }
};
