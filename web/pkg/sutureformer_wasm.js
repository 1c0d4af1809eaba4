/* @ts-self-types="./sutureformer_wasm.d.ts" */

/**
 * Per-frame labels: from [`densify`], [`parse_labels`] or a clip.
 */
export class Labels {
    static __wrap(ptr) {
        const obj = Object.create(Labels.prototype);
        obj.__wbg_ptr = ptr;
        LabelsFinalization.register(obj, obj.__wbg_ptr, obj);
        return obj;
    }
    __destroy_into_raw() {
        const ptr = this.__wbg_ptr;
        this.__wbg_ptr = 0;
        LabelsFinalization.unregister(this);
        return ptr;
    }
    free() {
        const ptr = this.__destroy_into_raw();
        wasm.__wbg_labels_free(ptr, 0);
    }
    /**
     * Confidence of each label.
     * @returns {Float64Array}
     */
    get confidence() {
        const ret = wasm.labels_confidence(this.__wbg_ptr);
        var v1 = getArrayF64FromWasm0(ret[0], ret[1]).slice();
        wasm.__wbindgen_free(ret[0], ret[1] * 8, 8);
        return v1;
    }
    /**
     * Video frame number of each label.
     * @returns {Uint32Array}
     */
    get frames() {
        const ret = wasm.labels_frames(this.__wbg_ptr);
        var v1 = getArrayU32FromWasm0(ret[0], ret[1]).slice();
        wasm.__wbindgen_free(ret[0], ret[1] * 4, 4);
        return v1;
    }
    /**
     * 1 where the label is a keyframe, else 0.
     * @returns {Uint8Array}
     */
    get isKeyframe() {
        const ret = wasm.labels_isKeyframe(this.__wbg_ptr);
        var v1 = getArrayU8FromWasm0(ret[0], ret[1]).slice();
        wasm.__wbindgen_free(ret[0], ret[1] * 1, 1);
        return v1;
    }
    /**
     * Number of labels.
     * @returns {number}
     */
    get length() {
        const ret = wasm.labels_length(this.__wbg_ptr);
        return ret >>> 0;
    }
    /**
     * Tip pixels, interleaved.
     * @returns {Float64Array}
     */
    get xy() {
        const ret = wasm.labels_xy(this.__wbg_ptr);
        var v1 = getArrayF64FromWasm0(ret[0], ret[1]).slice();
        wasm.__wbindgen_free(ret[0], ret[1] * 8, 8);
        return v1;
    }
}
if (Symbol.dispose) Labels.prototype[Symbol.dispose] = Labels.prototype.free;

/**
 * A prediction, in pixels.
 */
export class Prediction {
    static __wrap(ptr) {
        const obj = Object.create(Prediction.prototype);
        obj.__wbg_ptr = ptr;
        PredictionFinalization.register(obj, obj.__wbg_ptr, obj);
        return obj;
    }
    __destroy_into_raw() {
        const ptr = this.__wbg_ptr;
        this.__wbg_ptr = 0;
        PredictionFinalization.unregister(this);
        return ptr;
    }
    free() {
        const ptr = this.__destroy_into_raw();
        wasm.__wbg_prediction_free(ptr, 0);
    }
    /**
     * The extrapolator's goals the policy was guided by (the baseline path).
     * @returns {Float64Array}
     */
    get goals() {
        const ret = wasm.prediction_goals(this.__wbg_ptr);
        var v1 = getArrayF64FromWasm0(ret[0], ret[1]).slice();
        wasm.__wbindgen_free(ret[0], ret[1] * 8, 8);
        return v1;
    }
    /**
     * The predicted path, one point per future frame.
     * @returns {Float64Array}
     */
    get positions() {
        const ret = wasm.prediction_positions(this.__wbg_ptr);
        var v1 = getArrayF64FromWasm0(ret[0], ret[1]).slice();
        wasm.__wbindgen_free(ret[0], ret[1] * 8, 8);
        return v1;
    }
}
if (Symbol.dispose) Prediction.prototype[Symbol.dispose] = Prediction.prototype.free;

/**
 * A model taking one video frame at a time.
 */
export class Predictor {
    static __wrap(ptr) {
        const obj = Object.create(Predictor.prototype);
        obj.__wbg_ptr = ptr;
        PredictorFinalization.register(obj, obj.__wbg_ptr, obj);
        return obj;
    }
    __destroy_into_raw() {
        const ptr = this.__wbg_ptr;
        this.__wbg_ptr = 0;
        PredictorFinalization.unregister(this);
        return ptr;
    }
    free() {
        const ptr = this.__destroy_into_raw();
        wasm.__wbg_predictor_free(ptr, 0);
    }
    /**
     * The most frames a clip may push.
     * @returns {number}
     */
    get capacity() {
        const ret = wasm.predictor_capacity(this.__wbg_ptr);
        return ret >>> 0;
    }
    /**
     * Crop size `S`.
     * @returns {number}
     */
    get cropSize() {
        const ret = wasm.predictor_cropSize(this.__wbg_ptr);
        return ret >>> 0;
    }
    /**
     * The student compiled into the module, verified like any bundle.
     * @returns {Predictor}
     */
    static embedded() {
        const ret = wasm.predictor_embedded();
        if (ret[2]) {
            throw takeFromExternrefTable0(ret[1]);
        }
        return Predictor.__wrap(ret[0]);
    }
    /**
     * The test-time extrapolator of its manifest.
     * @returns {string}
     */
    get extrapolator() {
        let deferred1_0;
        let deferred1_1;
        try {
            const ret = wasm.predictor_extrapolator(this.__wbg_ptr);
            deferred1_0 = ret[0];
            deferred1_1 = ret[1];
            return getStringFromWasm0(ret[0], ret[1]);
        } finally {
            wasm.__wbindgen_free(deferred1_0, deferred1_1, 1);
        }
    }
    /**
     * A predictor from a bundle's four files (`model.json`, `weights.safetensors`,
     * `encoder.onnx`, `policy.onnx`), verified as the CLI verifies a bundle folder:
     * format version, every file's size and SHA-256, and the weights.
     * @param {Uint8Array | number[]} manifest
     * @param {Uint8Array | number[]} weights
     * @param {Uint8Array | number[]} encoder
     * @param {Uint8Array | number[]} policy
     * @returns {Predictor}
     */
    static fromBundle(manifest, weights, encoder, policy) {
        let ptr0, len0, ptr1, len1, ptr2, len2, ptr3, len3;
        try {
            ptr0 = passArray8ToWasm0(manifest, wasm.__wbindgen_malloc);
            len0 = WASM_VECTOR_LEN;
            ptr1 = passArray8ToWasm0(weights, wasm.__wbindgen_malloc);
            len1 = WASM_VECTOR_LEN;
            ptr2 = passArray8ToWasm0(encoder, wasm.__wbindgen_malloc);
            len2 = WASM_VECTOR_LEN;
            ptr3 = passArray8ToWasm0(policy, wasm.__wbindgen_malloc);
            len3 = WASM_VECTOR_LEN;
        } catch (e) {
            if (ptr3) { wasm.__wbindgen_free(ptr3, len3 * 1, 1); }
            if (ptr2) { wasm.__wbindgen_free(ptr2, len2 * 1, 1); }
            if (ptr1) { wasm.__wbindgen_free(ptr1, len1 * 1, 1); }
            if (ptr0) { wasm.__wbindgen_free(ptr0, len0 * 1, 1); }
            throw e;
        }
        const ret = wasm.predictor_fromBundle(ptr0, len0, ptr1, len1, ptr2, len2, ptr3, len3);
        if (ret[2]) {
            throw takeFromExternrefTable0(ret[1]);
        }
        return Predictor.__wrap(ret[0]);
    }
    /**
     * `causal` (streams) or `window`.
     * @returns {string}
     */
    get guidanceMode() {
        let deferred1_0;
        let deferred1_1;
        try {
            const ret = wasm.predictor_guidanceMode(this.__wbg_ptr);
            deferred1_0 = ret[0];
            deferred1_1 = ret[1];
            return getStringFromWasm0(ret[0], ret[1]);
        } finally {
            wasm.__wbindgen_free(deferred1_0, deferred1_1, 1);
        }
    }
    /**
     * Frames pushed since the last reset.
     * @returns {number}
     */
    get length() {
        const ret = wasm.predictor_length(this.__wbg_ptr);
        return ret >>> 0;
    }
    /**
     * The model's name (from its manifest).
     * @returns {string}
     */
    get name() {
        let deferred1_0;
        let deferred1_1;
        try {
            const ret = wasm.predictor_name(this.__wbg_ptr);
            deferred1_0 = ret[0];
            deferred1_1 = ret[1];
            return getStringFromWasm0(ret[0], ret[1]);
        } finally {
            wasm.__wbindgen_free(deferred1_0, deferred1_1, 1);
        }
    }
    /**
     * Observation stride.
     * @returns {number}
     */
    get obsStride() {
        const ret = wasm.predictor_obsStride(this.__wbg_ptr);
        return ret >>> 0;
    }
    /**
     * The observed (integer) tip pixels pushed so far.
     * @returns {Float64Array}
     */
    observed() {
        const ret = wasm.predictor_observed(this.__wbg_ptr);
        var v1 = getArrayF64FromWasm0(ret[0], ret[1]).slice();
        wasm.__wbindgen_free(ret[0], ret[1] * 8, 8);
        return v1;
    }
    /**
     * Predicts the tip over the next `n` frames.
     * @param {number} n
     * @returns {Prediction}
     */
    predict(n) {
        const ret = wasm.predictor_predict(this.__wbg_ptr, n);
        if (ret[2]) {
            throw takeFromExternrefTable0(ret[1]);
        }
        return Prediction.__wrap(ret[0]);
    }
    /**
     * Pushes the next frame with its needle tip at pixel `(x, y)` and annotation
     * `confidence` in `[0, 1]` (1 on a keyframe).
     * @param {ImageData} image
     * @param {number} x
     * @param {number} y
     * @param {number} confidence
     */
    pushImageData(image, x, y, confidence) {
        const ret = wasm.predictor_pushImageData(this.__wbg_ptr, image, x, y, confidence);
        if (ret[1]) {
            throw takeFromExternrefTable0(ret[0]);
        }
    }
    /**
     * [`push_window`](Self::push_window) from an `S×S` RGBA window, e.g.
     * `ctx.getImageData(x - S/2, y - S/2, S, S)` of the frame on a canvas (pixels
     * outside the canvas come back transparent black, as a crop's are 0), with `(x, y)`
     * from [`tip_pixel`]. Cheaper than `pushImageData`: only the window crosses into wasm.
     * @param {Uint8Array | number[]} window
     * @param {number} width
     * @param {number} height
     * @param {number} x
     * @param {number} y
     * @param {number} confidence
     */
    pushRgbaWindow(window, width, height, x, y, confidence) {
        const val2 = +width;
        const val3 = +height;
        const val4 = +x;
        const val5 = +y;
        const val6 = +confidence;
        const ptr0 = passArray8ToWasm0(window, wasm.__wbindgen_malloc);
        const len0 = WASM_VECTOR_LEN;
        const ret = wasm.predictor_pushRgbaWindow(this.__wbg_ptr, ptr0, len0, val2, val3, val4, val5, val6);
        if (ret[1]) {
            throw takeFromExternrefTable0(ret[0]);
        }
    }
    /**
     * [`push_image_data`](Self::push_image_data) from RGBA bytes (`width × height × 4`).
     * @param {Uint8Array | number[]} rgba
     * @param {number} width
     * @param {number} height
     * @param {number} x
     * @param {number} y
     * @param {number} confidence
     */
    pushRgba(rgba, width, height, x, y, confidence) {
        const val2 = +width;
        const val3 = +height;
        const val4 = +x;
        const val5 = +y;
        const val6 = +confidence;
        const ptr0 = passArray8ToWasm0(rgba, wasm.__wbindgen_malloc);
        const len0 = WASM_VECTOR_LEN;
        const ret = wasm.predictor_pushRgba(this.__wbg_ptr, ptr0, len0, val2, val3, val4, val5, val6);
        if (ret[1]) {
            throw takeFromExternrefTable0(ret[0]);
        }
    }
    /**
     * Pushes the next frame from its `S×S` RGB window (HWC, `S = cropSize`) centred on
     * integer tip pixel `(x, y)` of a `width × height` frame (what `pushRgba` cuts out
     * of a full frame; `SynthClip.renderWindow` renders exactly that).
     * @param {Uint8Array | number[]} window
     * @param {number} width
     * @param {number} height
     * @param {number} x
     * @param {number} y
     * @param {number} confidence
     */
    pushWindow(window, width, height, x, y, confidence) {
        const val2 = +width;
        const val3 = +height;
        const val4 = +x;
        const val5 = +y;
        const val6 = +confidence;
        const ptr0 = passArray8ToWasm0(window, wasm.__wbindgen_malloc);
        const len0 = WASM_VECTOR_LEN;
        const ret = wasm.predictor_pushWindow(this.__wbg_ptr, ptr0, len0, val2, val3, val4, val5, val6);
        if (ret[1]) {
            throw takeFromExternrefTable0(ret[0]);
        }
    }
    /**
     * Forgets every frame (a new clip follows).
     */
    reset() {
        const ret = wasm.predictor_reset(this.__wbg_ptr);
        if (ret[1]) {
            throw takeFromExternrefTable0(ret[0]);
        }
    }
    /**
     * The setting it was trained for, `kf6` or `kf3`.
     * @returns {string}
     */
    get setting() {
        let deferred1_0;
        let deferred1_1;
        try {
            const ret = wasm.predictor_setting(this.__wbg_ptr);
            deferred1_0 = ret[0];
            deferred1_1 = ret[1];
            return getStringFromWasm0(ret[0], ret[1]);
        } finally {
            wasm.__wbindgen_free(deferred1_0, deferred1_1, 1);
        }
    }
}
if (Symbol.dispose) Predictor.prototype[Symbol.dispose] = Predictor.prototype.free;

/**
 * ADE, FDE and discrete Fréchet distance of a path against the truth, in pixels.
 */
export class Scores {
    static __wrap(ptr) {
        const obj = Object.create(Scores.prototype);
        obj.__wbg_ptr = ptr;
        ScoresFinalization.register(obj, obj.__wbg_ptr, obj);
        return obj;
    }
    __destroy_into_raw() {
        const ptr = this.__wbg_ptr;
        this.__wbg_ptr = 0;
        ScoresFinalization.unregister(this);
        return ptr;
    }
    free() {
        const ptr = this.__destroy_into_raw();
        wasm.__wbg_scores_free(ptr, 0);
    }
    /**
     * Mean distance.
     * @returns {number}
     */
    get ade() {
        const ret = wasm.__wbg_get_scores_ade(this.__wbg_ptr);
        return ret;
    }
    /**
     * Final distance.
     * @returns {number}
     */
    get fde() {
        const ret = wasm.__wbg_get_scores_fde(this.__wbg_ptr);
        return ret;
    }
    /**
     * Discrete Fréchet distance.
     * @returns {number}
     */
    get frechet() {
        const ret = wasm.__wbg_get_scores_frechet(this.__wbg_ptr);
        return ret;
    }
    /**
     * Mean distance.
     * @param {number} arg0
     */
    set ade(arg0) {
        wasm.__wbg_set_scores_ade(this.__wbg_ptr, arg0);
    }
    /**
     * Final distance.
     * @param {number} arg0
     */
    set fde(arg0) {
        wasm.__wbg_set_scores_fde(this.__wbg_ptr, arg0);
    }
    /**
     * Discrete Fréchet distance.
     * @param {number} arg0
     */
    set frechet(arg0) {
        wasm.__wbg_set_scores_frechet(this.__wbg_ptr, arg0);
    }
}
if (Symbol.dispose) Scores.prototype[Symbol.dispose] = Scores.prototype.free;

/**
 * The embedded synthetic clip, rendered frame by frame.
 */
export class SynthClip {
    static __wrap(ptr) {
        const obj = Object.create(SynthClip.prototype);
        obj.__wbg_ptr = ptr;
        SynthClipFinalization.register(obj, obj.__wbg_ptr, obj);
        return obj;
    }
    __destroy_into_raw() {
        const ptr = this.__wbg_ptr;
        this.__wbg_ptr = 0;
        SynthClipFinalization.unregister(this);
        return ptr;
    }
    free() {
        const ptr = this.__destroy_into_raw();
        wasm.__wbg_synthclip_free(ptr, 0);
    }
    /**
     * The embedded clip (fixed seed, default scene distribution).
     * @returns {SynthClip}
     */
    static embedded() {
        const ret = wasm.synthclip_embedded();
        if (ret[2]) {
            throw takeFromExternrefTable0(ret[1]);
        }
        return SynthClip.__wrap(ret[0]);
    }
    /**
     * Frames per second.
     * @returns {number}
     */
    get fps() {
        const ret = wasm.synthclip_fps(this.__wbg_ptr);
        return ret;
    }
    /**
     * Frame height.
     * @returns {number}
     */
    get height() {
        const ret = wasm.synthclip_height(this.__wbg_ptr);
        return ret >>> 0;
    }
    /**
     * Its labels (the nine keyframes densified).
     * @returns {Labels}
     */
    labels() {
        const ret = wasm.synthclip_labels(this.__wbg_ptr);
        return Labels.__wrap(ret);
    }
    /**
     * Number of frames.
     * @returns {number}
     */
    get nFrames() {
        const ret = wasm.synthclip_nFrames(this.__wbg_ptr);
        return ret >>> 0;
    }
    /**
     * Frame `frame` as `ImageData`.
     * @param {number} frame
     * @returns {ImageData}
     */
    renderImageData(frame) {
        const ret = wasm.synthclip_renderImageData(this.__wbg_ptr, frame);
        if (ret[2]) {
            throw takeFromExternrefTable0(ret[1]);
        }
        return takeFromExternrefTable0(ret[0]);
    }
    /**
     * Frame `frame` as RGBA bytes.
     * @param {number} frame
     * @returns {Uint8Array}
     */
    renderRgba(frame) {
        const ret = wasm.synthclip_renderRgba(this.__wbg_ptr, frame);
        if (ret[3]) {
            throw takeFromExternrefTable0(ret[2]);
        }
        var v1 = getArrayU8FromWasm0(ret[0], ret[1]).slice();
        wasm.__wbindgen_free(ret[0], ret[1] * 1, 1);
        return v1;
    }
    /**
     * The `crop × crop` RGB window (HWC) of frame `frame` centred on pixel `(x, y)`,
     * rendering only the window (for `Predictor.pushWindow`).
     * @param {number} frame
     * @param {number} x
     * @param {number} y
     * @param {number} crop
     * @returns {Uint8Array}
     */
    renderWindow(frame, x, y, crop) {
        const ret = wasm.synthclip_renderWindow(this.__wbg_ptr, frame, x, y, crop);
        if (ret[3]) {
            throw takeFromExternrefTable0(ret[2]);
        }
        var v1 = getArrayU8FromWasm0(ret[0], ret[1]).slice();
        wasm.__wbindgen_free(ret[0], ret[1] * 1, 1);
        return v1;
    }
    /**
     * The rendered tip of every frame, interleaved.
     * @returns {Float64Array}
     */
    truth() {
        const ret = wasm.synthclip_truth(this.__wbg_ptr);
        var v1 = getArrayF64FromWasm0(ret[0], ret[1]).slice();
        wasm.__wbindgen_free(ret[0], ret[1] * 8, 8);
        return v1;
    }
    /**
     * Frame width.
     * @returns {number}
     */
    get width() {
        const ret = wasm.synthclip_width(this.__wbg_ptr);
        return ret >>> 0;
    }
}
if (Symbol.dispose) SynthClip.prototype[Symbol.dispose] = SynthClip.prototype.free;

/**
 * Densifies clicked keyframes (`frames[i]` strictly increasing, at `xy[2i], xy[2i+1]`)
 * into one label per frame with core's natural cubic spline.
 * @param {Uint32Array | number[]} frames
 * @param {Float64Array | number[]} xy
 * @param {number} width
 * @param {number} height
 * @returns {Labels}
 */
export function densify(frames, xy, width, height) {
    const val3 = +width;
    const val4 = +height;
    let ptr0, len0, ptr1, len1;
    try {
        ptr0 = passArray32ToWasm0(frames, wasm.__wbindgen_malloc);
        len0 = WASM_VECTOR_LEN;
        ptr1 = passArrayF64ToWasm0(xy, wasm.__wbindgen_malloc);
        len1 = WASM_VECTOR_LEN;
    } catch (e) {
        if (ptr1) { wasm.__wbindgen_free(ptr1, len1 * 8, 8); }
        if (ptr0) { wasm.__wbindgen_free(ptr0, len0 * 4, 4); }
        throw e;
    }
    const ret = wasm.densify(ptr0, len0, ptr1, len1, val3, val4);
    if (ret[2]) {
        throw takeFromExternrefTable0(ret[1]);
    }
    return Labels.__wrap(ret[0]);
}

/**
 * Draws a path (`observed`, `truth`, `prediction` or `baseline`) in the paper's colour.
 * @param {CanvasRenderingContext2D} ctx
 * @param {Float64Array | number[]} xy
 * @param {string} kind
 * @param {number} line_width
 */
export function drawPath(ctx, xy, kind, line_width) {
    const val3 = +line_width;
    let ptr0, len0, ptr1, len1;
    try {
        ptr0 = passArrayF64ToWasm0(xy, wasm.__wbindgen_malloc);
        len0 = WASM_VECTOR_LEN;
        ptr1 = passStringToWasm0(kind, wasm.__wbindgen_malloc, wasm.__wbindgen_realloc);
        len1 = WASM_VECTOR_LEN;
    } catch (e) {
        if (ptr1) { wasm.__wbindgen_free(ptr1, len1 * 1, 1); }
        if (ptr0) { wasm.__wbindgen_free(ptr0, len0 * 8, 8); }
        throw e;
    }
    const ret = wasm.drawPath(ctx, ptr0, len0, ptr1, len1, val3);
    if (ret[1]) {
        throw takeFromExternrefTable0(ret[0]);
    }
}

/**
 * The repository folder of the embedded bundle.
 * @returns {string}
 */
export function embeddedBundleDir() {
    let deferred1_0;
    let deferred1_1;
    try {
        const ret = wasm.embeddedBundleDir();
        deferred1_0 = ret[0];
        deferred1_1 = ret[1];
        return getStringFromWasm0(ret[0], ret[1]);
    } finally {
        wasm.__wbindgen_free(deferred1_0, deferred1_1, 1);
    }
}

/**
 * Continues the observed path `n` frames with extrapolator `method` (`hold`,
 * `constant-velocity`, `quadratic`, `circle`).
 * @param {string} method
 * @param {Float64Array | number[]} observed
 * @param {number} width
 * @param {number} height
 * @param {number} n
 * @returns {Float64Array}
 */
export function extrapolate(method, observed, width, height, n) {
    const val3 = +width;
    const val4 = +height;
    const val5 = +n;
    let ptr0, len0, ptr1, len1;
    try {
        ptr0 = passStringToWasm0(method, wasm.__wbindgen_malloc, wasm.__wbindgen_realloc);
        len0 = WASM_VECTOR_LEN;
        ptr1 = passArrayF64ToWasm0(observed, wasm.__wbindgen_malloc);
        len1 = WASM_VECTOR_LEN;
    } catch (e) {
        if (ptr1) { wasm.__wbindgen_free(ptr1, len1 * 8, 8); }
        if (ptr0) { wasm.__wbindgen_free(ptr0, len0 * 1, 1); }
        throw e;
    }
    const ret = wasm.extrapolate(ptr0, len0, ptr1, len1, val3, val4, val5);
    if (ret[3]) {
        throw takeFromExternrefTable0(ret[2]);
    }
    var v6 = getArrayF64FromWasm0(ret[0], ret[1]).slice();
    wasm.__wbindgen_free(ret[0], ret[1] * 8, 8);
    return v6;
}

/**
 * Observed frames under `setting` (`kf6`/`kf3`) of a trajectory with these per-frame
 * keyframe flags (1 = keyframe): frames `0..n` are observed, the rest predicted (core's
 * kfK split, method.md §2).
 * @param {Uint8Array | number[]} is_keyframe
 * @param {string} setting_name
 * @returns {number}
 */
export function observedFrames(is_keyframe, setting_name) {
    let ptr0, len0, ptr1, len1;
    try {
        ptr0 = passArray8ToWasm0(is_keyframe, wasm.__wbindgen_malloc);
        len0 = WASM_VECTOR_LEN;
        ptr1 = passStringToWasm0(setting_name, wasm.__wbindgen_malloc, wasm.__wbindgen_realloc);
        len1 = WASM_VECTOR_LEN;
    } catch (e) {
        if (ptr1) { wasm.__wbindgen_free(ptr1, len1 * 1, 1); }
        if (ptr0) { wasm.__wbindgen_free(ptr0, len0 * 1, 1); }
        throw e;
    }
    const ret = wasm.observedFrames(ptr0, len0, ptr1, len1);
    if (ret[2]) {
        throw takeFromExternrefTable0(ret[1]);
    }
    return ret[0] >>> 0;
}

/**
 * Parses a labels file in the reference format for a `width × height` clip.
 * @param {Uint8Array | number[]} text
 * @param {number} width
 * @param {number} height
 * @returns {Labels}
 */
export function parseLabels(text, width, height) {
    const val2 = +width;
    const val3 = +height;
    const ptr0 = passArray8ToWasm0(text, wasm.__wbindgen_malloc);
    const len0 = WASM_VECTOR_LEN;
    const ret = wasm.parseLabels(ptr0, len0, val2, val3);
    if (ret[2]) {
        throw takeFromExternrefTable0(ret[1]);
    }
    return Labels.__wrap(ret[0]);
}

/**
 * The CSS colour of a path kind.
 * @param {string} kind
 * @returns {string}
 */
export function pathColour(kind) {
    let deferred3_0;
    let deferred3_1;
    try {
        const ptr0 = passStringToWasm0(kind, wasm.__wbindgen_malloc, wasm.__wbindgen_realloc);
        const len0 = WASM_VECTOR_LEN;
        const ret = wasm.pathColour(ptr0, len0);
        var ptr2 = ret[0];
        var len2 = ret[1];
        if (ret[3]) {
            ptr2 = 0; len2 = 0;
            throw takeFromExternrefTable0(ret[2]);
        }
        deferred3_0 = ptr2;
        deferred3_1 = len2;
        return getStringFromWasm0(ptr2, len2);
    } finally {
        wasm.__wbindgen_free(deferred3_0, deferred3_1, 1);
    }
}

/**
 * Scores predicted points against true points (same length) over every frame.
 * @param {Float64Array | number[]} pred
 * @param {Float64Array | number[]} truth
 * @returns {Scores}
 */
export function score(pred, truth) {
    let ptr0, len0, ptr1, len1;
    try {
        ptr0 = passArrayF64ToWasm0(pred, wasm.__wbindgen_malloc);
        len0 = WASM_VECTOR_LEN;
        ptr1 = passArrayF64ToWasm0(truth, wasm.__wbindgen_malloc);
        len1 = WASM_VECTOR_LEN;
    } catch (e) {
        if (ptr1) { wasm.__wbindgen_free(ptr1, len1 * 8, 8); }
        if (ptr0) { wasm.__wbindgen_free(ptr0, len0 * 8, 8); }
        throw e;
    }
    const ret = wasm.score(ptr0, len0, ptr1, len1);
    if (ret[2]) {
        throw takeFromExternrefTable0(ret[1]);
    }
    return Scores.__wrap(ret[0]);
}

/**
 * Whether this build has WebAssembly SIMD128 on (it should: see `.cargo/config.toml`).
 * @returns {boolean}
 */
export function simd128() {
    const ret = wasm.simd128();
    return ret !== 0;
}

/**
 * The integer tip pixel `[x, y]` a clicked or labelled point `(x, y)` of a
 * `width × height` frame becomes (rounded half away from zero, clamped into the frame):
 * the crop centre `pushRgba` uses.
 * @param {number} width
 * @param {number} height
 * @param {number} x
 * @param {number} y
 * @returns {Int32Array}
 */
export function tipPixel(width, height, x, y) {
    const ret = wasm.tipPixel(width, height, x, y);
    if (ret[3]) {
        throw takeFromExternrefTable0(ret[2]);
    }
    var v1 = getArrayI32FromWasm0(ret[0], ret[1]).slice();
    wasm.__wbindgen_free(ret[0], ret[1] * 4, 4);
    return v1;
}

/**
 * The crate version.
 * @returns {string}
 */
export function version() {
    let deferred1_0;
    let deferred1_1;
    try {
        const ret = wasm.version();
        deferred1_0 = ret[0];
        deferred1_1 = ret[1];
        return getStringFromWasm0(ret[0], ret[1]);
    } finally {
        wasm.__wbindgen_free(deferred1_0, deferred1_1, 1);
    }
}
function __wbg_get_imports() {
    const import0 = {
        __proto__: null,
        __wbg_Error_208446807d0d1e30: function(arg0, arg1) {
            const ret = Error(getStringFromWasm0(arg0, arg1));
            return ret;
        },
        __wbg___wbindgen_throw_4c88d8bf264fd984: function(arg0, arg1) {
            throw new Error(getStringFromWasm0(arg0, arg1));
        },
        __wbg_arc_df3f7eb77e59876f: function() { return handleError(function (arg0, arg1, arg2, arg3, arg4, arg5) {
            arg0.arc(arg1, arg2, arg3, arg4, arg5);
        }, arguments); },
        __wbg_beginPath_ab690dc0c7efe6dc: function(arg0) {
            arg0.beginPath();
        },
        __wbg_data_bf4b5c8a5fc46441: function(arg0, arg1) {
            const ret = arg1.data;
            const ptr1 = passArray8ToWasm0(ret, wasm.__wbindgen_malloc);
            const len1 = WASM_VECTOR_LEN;
            getDataViewMemory0().setInt32((arg0 >>> 0) + 4 * 1, len1, true);
            getDataViewMemory0().setInt32((arg0 >>> 0) + 4 * 0, ptr1, true);
        },
        __wbg_fill_cb36fe21a8d46cd7: function(arg0) {
            arg0.fill();
        },
        __wbg_height_63914f938cb8dcb6: function(arg0) {
            const ret = arg0.height;
            return ret;
        },
        __wbg_lineTo_91262b25fb37c461: function(arg0, arg1, arg2) {
            arg0.lineTo(arg1, arg2);
        },
        __wbg_moveTo_b4cd3b0b7e1585a5: function(arg0, arg1, arg2) {
            arg0.moveTo(arg1, arg2);
        },
        __wbg_new_with_u8_clamped_array_and_sh_e5d757b60792d996: function() { return handleError(function (arg0, arg1, arg2, arg3) {
            const ret = new ImageData(getClampedArrayU8FromWasm0(arg0, arg1), arg2 >>> 0, arg3 >>> 0);
            return ret;
        }, arguments); },
        __wbg_of_e7ea0fcd535c1444: function(arg0, arg1) {
            const ret = Array.of(arg0, arg1);
            return ret;
        },
        __wbg_restore_f322d9dcee2d3472: function(arg0) {
            arg0.restore();
        },
        __wbg_save_1375b4c2f3596b8b: function(arg0) {
            arg0.save();
        },
        __wbg_setLineDash_01dfd4d9d06df1ea: function() { return handleError(function (arg0, arg1) {
            arg0.setLineDash(arg1);
        }, arguments); },
        __wbg_set_fillStyle_95fde67582a9c695: function(arg0, arg1, arg2) {
            arg0.fillStyle = getStringFromWasm0(arg1, arg2);
        },
        __wbg_set_lineCap_e73c68b48b40a360: function(arg0, arg1, arg2) {
            arg0.lineCap = getStringFromWasm0(arg1, arg2);
        },
        __wbg_set_lineJoin_c9ff5021d8b8197a: function(arg0, arg1, arg2) {
            arg0.lineJoin = getStringFromWasm0(arg1, arg2);
        },
        __wbg_set_lineWidth_12f039d09cd36dad: function(arg0, arg1) {
            arg0.lineWidth = arg1;
        },
        __wbg_set_strokeStyle_b90c8a6e0d37c80d: function(arg0, arg1, arg2) {
            arg0.strokeStyle = getStringFromWasm0(arg1, arg2);
        },
        __wbg_stroke_19fa3f3ec093bc25: function(arg0) {
            arg0.stroke();
        },
        __wbg_width_5f6c6b065ab41588: function(arg0) {
            const ret = arg0.width;
            return ret;
        },
        __wbindgen_generic_0000000000000001: function(arg0) {
            // Cast intrinsic for `F64 -> Externref`.
            const ret = arg0;
            return ret;
        },
        __wbindgen_init_externref_table: function() {
            const table = wasm.__wbindgen_externrefs;
            table.set(0, undefined);
            table.set(1024, undefined);
            table.set(1025, null);
            table.set(1026, true);
            table.set(1027, false);
        },
    };
    return {
        __proto__: null,
        "./sutureformer_wasm_bg.js": import0,
    };
}

const LabelsFinalization = (typeof FinalizationRegistry === 'undefined')
    ? { register: () => {}, unregister: () => {} }
    : new FinalizationRegistry(ptr => wasm.__wbg_labels_free(ptr, 1));
const PredictionFinalization = (typeof FinalizationRegistry === 'undefined')
    ? { register: () => {}, unregister: () => {} }
    : new FinalizationRegistry(ptr => wasm.__wbg_prediction_free(ptr, 1));
const PredictorFinalization = (typeof FinalizationRegistry === 'undefined')
    ? { register: () => {}, unregister: () => {} }
    : new FinalizationRegistry(ptr => wasm.__wbg_predictor_free(ptr, 1));
const ScoresFinalization = (typeof FinalizationRegistry === 'undefined')
    ? { register: () => {}, unregister: () => {} }
    : new FinalizationRegistry(ptr => wasm.__wbg_scores_free(ptr, 1));
const SynthClipFinalization = (typeof FinalizationRegistry === 'undefined')
    ? { register: () => {}, unregister: () => {} }
    : new FinalizationRegistry(ptr => wasm.__wbg_synthclip_free(ptr, 1));

function addToExternrefTable0(obj) {
    const idx = wasm.__externref_table_alloc();
    wasm.__wbindgen_externrefs.set(idx, obj);
    return idx;
}

function getArrayF64FromWasm0(ptr, len) {
    ptr = ptr >>> 0;
    return getFloat64ArrayMemory0().subarray(ptr / 8, ptr / 8 + len);
}

function getArrayI32FromWasm0(ptr, len) {
    ptr = ptr >>> 0;
    return getInt32ArrayMemory0().subarray(ptr / 4, ptr / 4 + len);
}

function getArrayU32FromWasm0(ptr, len) {
    ptr = ptr >>> 0;
    return getUint32ArrayMemory0().subarray(ptr / 4, ptr / 4 + len);
}

function getArrayU8FromWasm0(ptr, len) {
    ptr = ptr >>> 0;
    return getUint8ArrayMemory0().subarray(ptr / 1, ptr / 1 + len);
}

function getClampedArrayU8FromWasm0(ptr, len) {
    ptr = ptr >>> 0;
    return getUint8ClampedArrayMemory0().subarray(ptr / 1, ptr / 1 + len);
}

let cachedDataViewMemory0 = null;
function getDataViewMemory0() {
    if (cachedDataViewMemory0 === null || cachedDataViewMemory0.buffer.detached === true || (cachedDataViewMemory0.buffer.detached === undefined && cachedDataViewMemory0.buffer !== wasm.memory.buffer)) {
        cachedDataViewMemory0 = new DataView(wasm.memory.buffer);
    }
    return cachedDataViewMemory0;
}

let cachedFloat64ArrayMemory0 = null;
function getFloat64ArrayMemory0() {
    if (cachedFloat64ArrayMemory0 === null || cachedFloat64ArrayMemory0.byteLength === 0) {
        cachedFloat64ArrayMemory0 = new Float64Array(wasm.memory.buffer);
    }
    return cachedFloat64ArrayMemory0;
}

let cachedInt32ArrayMemory0 = null;
function getInt32ArrayMemory0() {
    if (cachedInt32ArrayMemory0 === null || cachedInt32ArrayMemory0.byteLength === 0) {
        cachedInt32ArrayMemory0 = new Int32Array(wasm.memory.buffer);
    }
    return cachedInt32ArrayMemory0;
}

function getStringFromWasm0(ptr, len) {
    ptr = ptr >>> 0;
    return decodeText(getUint8ArrayMemory0().subarray(ptr, ptr + len));
}

let cachedUint32ArrayMemory0 = null;
function getUint32ArrayMemory0() {
    if (cachedUint32ArrayMemory0 === null || cachedUint32ArrayMemory0.byteLength === 0) {
        cachedUint32ArrayMemory0 = new Uint32Array(wasm.memory.buffer);
    }
    return cachedUint32ArrayMemory0;
}

let cachedUint8ArrayMemory0 = null;
function getUint8ArrayMemory0() {
    if (cachedUint8ArrayMemory0 === null || cachedUint8ArrayMemory0.byteLength === 0) {
        cachedUint8ArrayMemory0 = new Uint8Array(wasm.memory.buffer);
    }
    return cachedUint8ArrayMemory0;
}

let cachedUint8ClampedArrayMemory0 = null;
function getUint8ClampedArrayMemory0() {
    if (cachedUint8ClampedArrayMemory0 === null || cachedUint8ClampedArrayMemory0.byteLength === 0) {
        cachedUint8ClampedArrayMemory0 = new Uint8ClampedArray(wasm.memory.buffer);
    }
    return cachedUint8ClampedArrayMemory0;
}

function handleError(f, args) {
    try {
        return f.apply(this, args);
    } catch (e) {
        const idx = addToExternrefTable0(e);
        wasm.__wbindgen_exn_store(idx);
    }
}

function passArray32ToWasm0(arg, malloc) {
    const ptr = malloc(arg.length * 4, 4) >>> 0;
    getUint32ArrayMemory0().set(arg, ptr / 4);
    WASM_VECTOR_LEN = arg.length;
    return ptr;
}

function passArray8ToWasm0(arg, malloc) {
    const ptr = malloc(arg.length * 1, 1) >>> 0;
    getUint8ArrayMemory0().set(arg, ptr / 1);
    WASM_VECTOR_LEN = arg.length;
    return ptr;
}

function passArrayF64ToWasm0(arg, malloc) {
    const ptr = malloc(arg.length * 8, 8) >>> 0;
    getFloat64ArrayMemory0().set(arg, ptr / 8);
    WASM_VECTOR_LEN = arg.length;
    return ptr;
}

function passStringToWasm0(arg, malloc, realloc) {
    if (realloc === undefined) {
        const buf = cachedTextEncoder.encode(arg);
        const ptr = malloc(buf.length, 1) >>> 0;
        getUint8ArrayMemory0().subarray(ptr, ptr + buf.length).set(buf);
        WASM_VECTOR_LEN = buf.length;
        return ptr;
    }

    let len = arg.length;
    let ptr = malloc(len, 1) >>> 0;

    const mem = getUint8ArrayMemory0();

    let offset = 0;

    for (; offset < len; offset++) {
        const code = arg.charCodeAt(offset);
        if (code > 0x7F) break;
        mem[ptr + offset] = code;
    }
    if (offset !== len) {
        if (offset !== 0) {
            arg = arg.slice(offset);
        }
        ptr = realloc(ptr, len, len = offset + arg.length * 3, 1) >>> 0;
        const view = getUint8ArrayMemory0().subarray(ptr + offset, ptr + len);
        const ret = cachedTextEncoder.encodeInto(arg, view);

        offset += ret.written;
        ptr = realloc(ptr, len, offset, 1) >>> 0;
    }

    WASM_VECTOR_LEN = offset;
    return ptr;
}

function takeFromExternrefTable0(idx) {
    const value = wasm.__wbindgen_externrefs.get(idx);
    wasm.__externref_table_dealloc(idx);
    return value;
}

let cachedTextDecoder = new TextDecoder('utf-8', { ignoreBOM: true });
cachedTextDecoder.decode();
const MAX_SAFARI_DECODE_BYTES = 2146435072;
let numBytesDecoded = 0;
function decodeText(bytes) {
    numBytesDecoded += bytes.length;
    if (numBytesDecoded >= MAX_SAFARI_DECODE_BYTES) {
        cachedTextDecoder = new TextDecoder('utf-8', { ignoreBOM: true });
        cachedTextDecoder.decode();
        numBytesDecoded = bytes.length;
    }
    return cachedTextDecoder.decode(bytes);
}

const cachedTextEncoder = new TextEncoder();

if (!('encodeInto' in cachedTextEncoder)) {
    cachedTextEncoder.encodeInto = function (arg, view) {
        const buf = cachedTextEncoder.encode(arg);
        view.set(buf);
        return {
            read: arg.length,
            written: buf.length
        };
    };
}

let WASM_VECTOR_LEN = 0;

let wasmModule, wasmInstance, wasm;
function __wbg_finalize_init(instance, module) {
    wasmInstance = instance;
    wasm = instance.exports;
    wasmModule = module;
    cachedDataViewMemory0 = null;
    cachedFloat64ArrayMemory0 = null;
    cachedInt32ArrayMemory0 = null;
    cachedUint32ArrayMemory0 = null;
    cachedUint8ArrayMemory0 = null;
    cachedUint8ClampedArrayMemory0 = null;
    wasm.__wbindgen_start();
    return wasm;
}

async function __wbg_load(module, imports) {
    if (typeof Response === 'function' && module instanceof Response) {
        if (!module.ok) {
            throw new Error(`failed to fetch Wasm: ${module.status} ${module.statusText} fetching '${module.url}'`);
        }

        if (typeof WebAssembly.instantiateStreaming === 'function') {
            try {
                return await WebAssembly.instantiateStreaming(module, imports);
            } catch (e) {
                const validResponse = expectedResponseType(module.type);

                if (validResponse && module.headers.get('Content-Type') !== 'application/wasm') {
                    console.warn("`WebAssembly.instantiateStreaming` failed because your server does not serve Wasm with `application/wasm` MIME type. Falling back to `WebAssembly.instantiate` which is slower. Original error:\n", e);

                } else { throw e; }
            }
        }

        const bytes = await module.arrayBuffer();
        return await WebAssembly.instantiate(bytes, imports);
    } else {
        const instance = await WebAssembly.instantiate(module, imports);

        if (instance instanceof WebAssembly.Instance) {
            return { instance, module };
        } else {
            return instance;
        }
    }

    function expectedResponseType(type) {
        switch (type) {
            case 'basic': case 'cors': case 'default': return true;
        }
        return false;
    }
}

function initSync(module) {
    if (wasm !== undefined) return wasm;


    if (module !== undefined) {
        if (Object.getPrototypeOf(module) === Object.prototype) {
            ({module} = module)
        } else {
            console.warn('using deprecated parameters for `initSync()`; pass a single object instead')
        }
    }

    const imports = __wbg_get_imports();
    if (!(module instanceof WebAssembly.Module)) {
        module = new WebAssembly.Module(module);
    }
    const instance = new WebAssembly.Instance(module, imports);
    return __wbg_finalize_init(instance, module);
}

let __wbg_init_promise;
async function __wbg_init(module_or_path) {
    if (wasm !== undefined) return wasm;
    if (__wbg_init_promise === undefined) {
        __wbg_init_promise = __wbg_init_once(module_or_path);
        __wbg_init_promise.catch(() => { __wbg_init_promise = undefined; });
    }
    return __wbg_init_promise;
}

async function __wbg_init_once(module_or_path) {

    if (module_or_path !== undefined) {
        if (Object.getPrototypeOf(module_or_path) === Object.prototype) {
            ({module_or_path} = module_or_path)
        } else {
            console.warn('using deprecated parameters for the initialization function; pass a single object instead')
        }
    }

    if (module_or_path === undefined) {
        module_or_path = new URL('sutureformer_wasm_bg.wasm', import.meta.url);
    }
    const imports = __wbg_get_imports();

    if (typeof module_or_path === 'string' || (typeof Request === 'function' && module_or_path instanceof Request) || (typeof URL === 'function' && module_or_path instanceof URL)) {
        module_or_path = fetch(module_or_path);
    }

    const { instance, module } = await __wbg_load(await module_or_path, imports);

    return __wbg_finalize_init(instance, module);
}

export { initSync, __wbg_init as default };
