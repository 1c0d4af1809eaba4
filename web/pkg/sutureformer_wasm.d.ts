/* tslint:disable */
/* eslint-disable */

/**
 * Per-frame labels: from [`densify`], [`parse_labels`] or a clip.
 */
export class Labels {
    private constructor();
    free(): void;
    [Symbol.dispose](): void;
    /**
     * Confidence of each label.
     */
    readonly confidence: Float64Array;
    /**
     * Video frame number of each label.
     */
    readonly frames: Uint32Array;
    /**
     * 1 where the label is a keyframe, else 0.
     */
    readonly isKeyframe: Uint8Array;
    /**
     * Number of labels.
     */
    readonly length: number;
    /**
     * Tip pixels, interleaved.
     */
    readonly xy: Float64Array;
}

/**
 * A prediction, in pixels.
 */
export class Prediction {
    private constructor();
    free(): void;
    [Symbol.dispose](): void;
    /**
     * The extrapolator's goals the policy was guided by (the baseline path).
     */
    readonly goals: Float64Array;
    /**
     * The predicted path, one point per future frame.
     */
    readonly positions: Float64Array;
}

/**
 * A model taking one video frame at a time.
 */
export class Predictor {
    private constructor();
    free(): void;
    [Symbol.dispose](): void;
    /**
     * The student compiled into the module, verified like any bundle.
     */
    static embedded(): Predictor;
    /**
     * A predictor from a bundle's four files (`model.json`, `weights.safetensors`,
     * `encoder.onnx`, `policy.onnx`), verified as the CLI verifies a bundle folder:
     * format version, every file's size and SHA-256, and the weights.
     */
    static fromBundle(manifest: Uint8Array | number[], weights: Uint8Array | number[], encoder: Uint8Array | number[], policy: Uint8Array | number[]): Predictor;
    /**
     * The observed (integer) tip pixels pushed so far.
     */
    observed(): Float64Array;
    /**
     * Predicts the tip over the next `n` frames.
     */
    predict(n: number): Prediction;
    /**
     * Pushes the next frame with its needle tip at pixel `(x, y)` and annotation
     * `confidence` in `[0, 1]` (1 on a keyframe).
     */
    pushImageData(image: ImageData, x: number, y: number, confidence: number): void;
    /**
     * [`push_window`](Self::push_window) from an `S×S` RGBA window, e.g.
     * `ctx.getImageData(x - S/2, y - S/2, S, S)` of the frame on a canvas (pixels
     * outside the canvas come back transparent black, as a crop's are 0), with `(x, y)`
     * from [`tip_pixel`]. Cheaper than `pushImageData`: only the window crosses into wasm.
     */
    pushRgbaWindow(window: Uint8Array | number[], width: number, height: number, x: number, y: number, confidence: number): void;
    /**
     * [`push_image_data`](Self::push_image_data) from RGBA bytes (`width × height × 4`).
     */
    pushRgba(rgba: Uint8Array | number[], width: number, height: number, x: number, y: number, confidence: number): void;
    /**
     * Pushes the next frame from its `S×S` RGB window (HWC, `S = cropSize`) centred on
     * integer tip pixel `(x, y)` of a `width × height` frame (what `pushRgba` cuts out
     * of a full frame; `SynthClip.renderWindow` renders exactly that).
     */
    pushWindow(window: Uint8Array | number[], width: number, height: number, x: number, y: number, confidence: number): void;
    /**
     * Forgets every frame (a new clip follows).
     */
    reset(): void;
    /**
     * The most frames a clip may push.
     */
    readonly capacity: number;
    /**
     * Crop size `S`.
     */
    readonly cropSize: number;
    /**
     * The test-time extrapolator of its manifest.
     */
    readonly extrapolator: string;
    /**
     * `causal` (streams) or `window`.
     */
    readonly guidanceMode: string;
    /**
     * Frames pushed since the last reset.
     */
    readonly length: number;
    /**
     * The model's name (from its manifest).
     */
    readonly name: string;
    /**
     * Observation stride.
     */
    readonly obsStride: number;
    /**
     * The setting it was trained for, `kf6` or `kf3`.
     */
    readonly setting: string;
}

/**
 * ADE, FDE and discrete Fréchet distance of a path against the truth, in pixels.
 */
export class Scores {
    private constructor();
    free(): void;
    [Symbol.dispose](): void;
    /**
     * Mean distance.
     */
    ade: number;
    /**
     * Final distance.
     */
    fde: number;
    /**
     * Discrete Fréchet distance.
     */
    frechet: number;
}

/**
 * The embedded synthetic clip, rendered frame by frame.
 */
export class SynthClip {
    private constructor();
    free(): void;
    [Symbol.dispose](): void;
    /**
     * The embedded clip (fixed seed, default scene distribution).
     */
    static embedded(): SynthClip;
    /**
     * Its labels (the nine keyframes densified).
     */
    labels(): Labels;
    /**
     * Frame `frame` as `ImageData`.
     */
    renderImageData(frame: number): ImageData;
    /**
     * Frame `frame` as RGBA bytes.
     */
    renderRgba(frame: number): Uint8Array;
    /**
     * The `crop × crop` RGB window (HWC) of frame `frame` centred on pixel `(x, y)`,
     * rendering only the window (for `Predictor.pushWindow`).
     */
    renderWindow(frame: number, x: number, y: number, crop: number): Uint8Array;
    /**
     * The rendered tip of every frame, interleaved.
     */
    truth(): Float64Array;
    /**
     * Frames per second.
     */
    readonly fps: number;
    /**
     * Frame height.
     */
    readonly height: number;
    /**
     * Number of frames.
     */
    readonly nFrames: number;
    /**
     * Frame width.
     */
    readonly width: number;
}

/**
 * Densifies clicked keyframes (`frames[i]` strictly increasing, at `xy[2i], xy[2i+1]`)
 * into one label per frame with core's natural cubic spline.
 */
export function densify(frames: Uint32Array | number[], xy: Float64Array | number[], width: number, height: number): Labels;

/**
 * Draws a path (`observed`, `truth`, `prediction` or `baseline`) in the paper's colour.
 */
export function drawPath(ctx: CanvasRenderingContext2D, xy: Float64Array | number[], kind: string, line_width: number): void;

/**
 * The repository folder of the embedded bundle.
 */
export function embeddedBundleDir(): string;

/**
 * Continues the observed path `n` frames with extrapolator `method` (`hold`,
 * `constant-velocity`, `quadratic`, `circle`).
 */
export function extrapolate(method: string, observed: Float64Array | number[], width: number, height: number, n: number): Float64Array;

/**
 * Observed frames under `setting` (`kf6`/`kf3`) of a trajectory with these per-frame
 * keyframe flags (1 = keyframe): frames `0..n` are observed, the rest predicted (core's
 * kfK split, method.md §2).
 */
export function observedFrames(is_keyframe: Uint8Array | number[], setting_name: string): number;

/**
 * Parses a labels file in the reference format for a `width × height` clip.
 */
export function parseLabels(text: Uint8Array | number[], width: number, height: number): Labels;

/**
 * The CSS colour of a path kind.
 */
export function pathColour(kind: string): string;

/**
 * Scores predicted points against true points (same length) over every frame.
 */
export function score(pred: Float64Array | number[], truth: Float64Array | number[]): Scores;

/**
 * Whether this build has WebAssembly SIMD128 on (it should: see `.cargo/config.toml`).
 */
export function simd128(): boolean;

/**
 * The integer tip pixel `[x, y]` a clicked or labelled point `(x, y)` of a
 * `width × height` frame becomes (rounded half away from zero, clamped into the frame):
 * the crop centre `pushRgba` uses.
 */
export function tipPixel(width: number, height: number, x: number, y: number): Int32Array;

/**
 * The crate version.
 */
export function version(): string;

export type InitInput = RequestInfo | URL | Response | BufferSource | WebAssembly.Module;

export interface InitOutput {
    readonly memory: WebAssembly.Memory;
    readonly __wbg_get_scores_ade: (a: number) => number;
    readonly __wbg_get_scores_fde: (a: number) => number;
    readonly __wbg_get_scores_frechet: (a: number) => number;
    readonly __wbg_labels_free: (a: number, b: number) => void;
    readonly __wbg_prediction_free: (a: number, b: number) => void;
    readonly __wbg_predictor_free: (a: number, b: number) => void;
    readonly __wbg_scores_free: (a: number, b: number) => void;
    readonly __wbg_set_scores_ade: (a: number, b: number) => void;
    readonly __wbg_set_scores_fde: (a: number, b: number) => void;
    readonly __wbg_set_scores_frechet: (a: number, b: number) => void;
    readonly __wbg_synthclip_free: (a: number, b: number) => void;
    readonly densify: (a: number, b: number, c: number, d: number, e: number, f: number) => [number, number, number];
    readonly drawPath: (a: any, b: number, c: number, d: number, e: number, f: number) => [number, number];
    readonly embeddedBundleDir: () => [number, number];
    readonly extrapolate: (a: number, b: number, c: number, d: number, e: number, f: number, g: number) => [number, number, number, number];
    readonly labels_confidence: (a: number) => [number, number];
    readonly labels_frames: (a: number) => [number, number];
    readonly labels_isKeyframe: (a: number) => [number, number];
    readonly labels_length: (a: number) => number;
    readonly labels_xy: (a: number) => [number, number];
    readonly observedFrames: (a: number, b: number, c: number, d: number) => [number, number, number];
    readonly parseLabels: (a: number, b: number, c: number, d: number) => [number, number, number];
    readonly pathColour: (a: number, b: number) => [number, number, number, number];
    readonly prediction_goals: (a: number) => [number, number];
    readonly prediction_positions: (a: number) => [number, number];
    readonly predictor_capacity: (a: number) => number;
    readonly predictor_cropSize: (a: number) => number;
    readonly predictor_embedded: () => [number, number, number];
    readonly predictor_extrapolator: (a: number) => [number, number];
    readonly predictor_fromBundle: (a: number, b: number, c: number, d: number, e: number, f: number, g: number, h: number) => [number, number, number];
    readonly predictor_guidanceMode: (a: number) => [number, number];
    readonly predictor_length: (a: number) => number;
    readonly predictor_name: (a: number) => [number, number];
    readonly predictor_obsStride: (a: number) => number;
    readonly predictor_observed: (a: number) => [number, number];
    readonly predictor_predict: (a: number, b: number) => [number, number, number];
    readonly predictor_pushImageData: (a: number, b: any, c: number, d: number, e: number) => [number, number];
    readonly predictor_pushRgba: (a: number, b: number, c: number, d: number, e: number, f: number, g: number, h: number) => [number, number];
    readonly predictor_pushRgbaWindow: (a: number, b: number, c: number, d: number, e: number, f: number, g: number, h: number) => [number, number];
    readonly predictor_pushWindow: (a: number, b: number, c: number, d: number, e: number, f: number, g: number, h: number) => [number, number];
    readonly predictor_reset: (a: number) => [number, number];
    readonly predictor_setting: (a: number) => [number, number];
    readonly score: (a: number, b: number, c: number, d: number) => [number, number, number];
    readonly simd128: () => number;
    readonly synthclip_embedded: () => [number, number, number];
    readonly synthclip_fps: (a: number) => number;
    readonly synthclip_height: (a: number) => number;
    readonly synthclip_labels: (a: number) => number;
    readonly synthclip_nFrames: (a: number) => number;
    readonly synthclip_renderImageData: (a: number, b: number) => [number, number, number];
    readonly synthclip_renderRgba: (a: number, b: number) => [number, number, number, number];
    readonly synthclip_renderWindow: (a: number, b: number, c: number, d: number, e: number) => [number, number, number, number];
    readonly synthclip_truth: (a: number) => [number, number];
    readonly synthclip_width: (a: number) => number;
    readonly tipPixel: (a: number, b: number, c: number, d: number) => [number, number, number, number];
    readonly version: () => [number, number];
    readonly __wbindgen_exn_store: (a: number) => void;
    readonly __externref_table_alloc: () => number;
    readonly __wbindgen_externrefs: WebAssembly.Table;
    readonly __wbindgen_malloc: (a: number, b: number) => number;
    readonly __wbindgen_free: (a: number, b: number, c: number) => void;
    readonly __externref_table_dealloc: (a: number) => void;
    readonly __wbindgen_realloc: (a: number, b: number, c: number, d: number) => number;
    readonly __wbindgen_start: () => void;
}

export type SyncInitInput = BufferSource | WebAssembly.Module;

/**
 * Instantiates the given `module`, which can either be bytes or
 * a precompiled `WebAssembly.Module`.
 *
 * @param {{ module: SyncInitInput }} module - Passing `SyncInitInput` directly is deprecated.
 *
 * @returns {InitOutput}
 */
export function initSync(module: { module: SyncInitInput } | SyncInitInput): InitOutput;

/**
 * If `module_or_path` is {RequestInfo} or {URL}, makes a request and
 * for everything else, calls `WebAssembly.instantiate` directly.
 *
 * @param {{ module_or_path: InitInput | Promise<InitInput> }} module_or_path - Passing `InitInput` directly is deprecated.
 *
 * @returns {Promise<InitOutput>}
 */
export default function __wbg_init (module_or_path?: { module_or_path: InitInput | Promise<InitInput> } | InitInput | Promise<InitInput>): Promise<InitOutput>;
