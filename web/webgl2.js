// What the page does for wgpu's WebGL2 backend, which it takes when the
// browser has no WebGPU adapter. Steps 2 and 3 work around SwiftShader, the
// software rasteriser a browser runs WebGL2 on when there is no GPU, and
// apply only there; window.mapwright_webgl2 says what took effect, and
// `?webgl2=plain` in the address turns them off. A finished intel session
// (6 846 nodes), tests/browser/bench.mjs: 1280×800 17.0 and 16.6 ms a
// frame (the display's 60 Hz) against 36.5 and 36.3 ms plain; 1920×1080
// 23.7 against 55.9 ms. The e2e test finds no pixel that differs.
//
// 1. An opaque context. wgpu asks the canvas for a context with only
//    `antialias: false`, and a canvas keeps the attributes of its first
//    getContext call, so the page asks first, for an opaque one: the
//    compositor need not blend the canvas.
// 2. egui's fragment shader, settled. It branches on two uniforms this app
//    holds at 0: `predictable_texture_filtering` (eframe's default) and
//    `dithering` (off in web/src/web.rs). SwiftShader runs both sides of a
//    branch for every pixel, so the unused manual-filtering path made
//    egui's widgets cost ~80 ns a pixel (a full-window egui fill: 115 →
//    44–52 ms a frame with the branches settled). The GLSL that wgpu hands
//    WebGL is rewritten with them settled; if naga's output ever changes
//    and the patterns miss, the shader stays as it was.
// 3. No present copy. wgpu draws the frame into a texture and presents it
//    with a blitFramebuffer that flips it vertically, a full-window copy
//    that SwiftShader does slowly (four a frame at 1280×800: 65.7 ms,
//    against 33.7 ms for four full-screen textured draws). The frame's
//    render pass is sent to the canvas itself instead, and CSS flips the
//    canvas (see renderToCanvas).

const state = { opaque: false, shader: 0, present: 0, direct: 0, flipped: false };
window.mapwright_webgl2 = state;

// Prepares `canvas` for wgpu if it will take WebGL2: when the browser has
// no WebGPU adapter (headless Chromium has `navigator.gpu`, with none).
export async function prepare(canvas) {
  const adapter = navigator.gpu ? await navigator.gpu.requestAdapter().catch(() => null) : null;
  if (adapter) return;
  const gl = canvas.getContext('webgl2', { alpha: false, antialias: false, depth: false, stencil: false });
  if (!gl) return;
  state.opaque = !gl.getContextAttributes().alpha;
  const info = gl.getExtension('WEBGL_debug_renderer_info');
  const renderer = info ? gl.getParameter(info.UNMASKED_RENDERER_WEBGL) : '';
  state.renderer = renderer;
  // `?webgl2=plain`: wgpu's GL calls as they are (to compare, or should a
  // rewrite misbehave).
  if (!/SwiftShader/i.test(renderer) || new URLSearchParams(location.search).get('webgl2') === 'plain') return;
  settleEguiShader(gl);
  renderToCanvas(gl, canvas);
}

function settleEguiShader(gl) {
  const shaderSource = gl.shaderSource.bind(gl);
  gl.shaderSource = (shader, text) => {
    if (text.includes('predictable_texture_filtering')) {
      const settled = text
        .replace(/uint (_e\d+) = (_group_\d+_binding_\d+_fs)\.predictable_texture_filtering;(\s*)if \(\(\1 == 0u\)\) \{/,
          'uint $1 = $2.predictable_texture_filtering;$3if (true) {')
        .replace(/uint (_e\d+) = (_group_\d+_binding_\d+_fs)\.dithering;(\s*)if \(\(\1 == 1u\)\) \{/,
          'uint $1 = $2.dithering;$3if (false) {');
      if (settled !== text) state.shader += 1;
      text = settled;
    }
    shaderSource(shader, text);
  };
}

// Renders wgpu's frame straight into the canvas. wgpu draws a frame into
// a texture of its own, in wgpu's row order (row 0 the top), and presents
// it by a flipping copy to the canvas. Here the render pass that targets
// that texture is sent to the canvas's drawing buffer instead: the same
// pixels land in the same rows, and the canvas is shown flipped by CSS,
// which the compositor does for nothing. The present then has nothing to
// copy. A frame texture not yet seen (the first, or a new one after a
// resize) is copied once by a draw, unflipped as the canvas is flipped,
// and its later frames go straight to the canvas.
function renderToCanvas(gl, canvas) {
  const program = copyProgram(gl);
  if (!program) return;
  canvas.style.transform = 'scaleY(-1)';
  state.flipped = true;
  let frameTexture = null;
  let direct = false;
  const bindFramebuffer = gl.bindFramebuffer.bind(gl);
  const attach = gl.framebufferTexture2D.bind(gl);
  gl.framebufferTexture2D = (target, attachment, textarget, texture, level) => {
    attach(target, attachment, textarget, texture, level);
    if (texture !== null && texture === frameTexture && target === gl.DRAW_FRAMEBUFFER
      && attachment === gl.COLOR_ATTACHMENT0 && level === 0) {
      bindFramebuffer(gl.DRAW_FRAMEBUFFER, null);
      direct = true;
    }
  };
  // The canvas's one colour buffer is BACK, not an attachment.
  const drawBuffers = gl.drawBuffers.bind(gl);
  gl.drawBuffers = (buffers) => drawBuffers(
    direct && gl.getParameter(gl.DRAW_FRAMEBUFFER_BINDING) === null ? [gl.BACK] : buffers);
  const blit = gl.blitFramebuffer.bind(gl);
  gl.blitFramebuffer = (sx0, sy0, sx1, sy1, dx0, dy0, dx1, dy1, mask, filter) => {
    const presents = mask === gl.COLOR_BUFFER_BIT && sx0 === 0 && sy1 === 0 && dx0 === 0 && dy0 === 0
      && sx1 === dx1 && sy0 === dy1 && gl.getParameter(gl.DRAW_FRAMEBUFFER_BINDING) === null;
    const source = presents && gl.getFramebufferAttachmentParameter(
      gl.READ_FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.FRAMEBUFFER_ATTACHMENT_OBJECT_NAME);
    if (!(source instanceof WebGLTexture)) {
      blit(sx0, sy0, sx1, sy1, dx0, dy0, dx1, dy1, mask, filter);
      return;
    }
    if (source === frameTexture && direct) {
      state.direct += 1;
    } else {
      frameTexture = source;
      drawTexture(gl, program, source, dx1, dy1);
      state.present += 1;
    }
    direct = false;
  };
}

// A full-screen triangle that copies a texture texel for pixel.
function copyProgram(gl) {
  const compile = (type, text) => {
    const s = gl.createShader(type);
    gl.shaderSource(s, text);
    gl.compileShader(s);
    return s;
  };
  const program = gl.createProgram();
  gl.attachShader(program, compile(gl.VERTEX_SHADER, `#version 300 es
    void main() {
      vec2 p = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
      gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0);
    }`));
  gl.attachShader(program, compile(gl.FRAGMENT_SHADER, `#version 300 es
    precision highp float;
    uniform highp sampler2D frame;
    out vec4 color;
    void main() {
      color = texelFetch(frame, ivec2(gl_FragCoord.xy), 0);
    }`));
  gl.linkProgram(program);
  if (!gl.getProgramParameter(program, gl.LINK_STATUS)) return null;
  return { program, frame: gl.getUniformLocation(program, 'frame'), vao: gl.createVertexArray() };
}

// Copies `texture` into the canvas (the draw framebuffer), restoring every
// piece of GL state it touches.
function drawTexture(gl, copy, texture, width, height) {
  const saved = {
    program: gl.getParameter(gl.CURRENT_PROGRAM),
    vao: gl.getParameter(gl.VERTEX_ARRAY_BINDING),
    unit: gl.getParameter(gl.ACTIVE_TEXTURE),
    viewport: gl.getParameter(gl.VIEWPORT),
    mask: gl.getParameter(gl.COLOR_WRITEMASK),
    enabled: [gl.BLEND, gl.SCISSOR_TEST, gl.DEPTH_TEST, gl.STENCIL_TEST, gl.CULL_FACE, gl.RASTERIZER_DISCARD]
      .map((cap) => [cap, gl.isEnabled(cap)]),
  };
  gl.activeTexture(gl.TEXTURE0);
  const bound = gl.getParameter(gl.TEXTURE_BINDING_2D);
  const sampler = gl.getParameter(gl.SAMPLER_BINDING);
  for (const [cap] of saved.enabled) gl.disable(cap);
  gl.colorMask(true, true, true, true);
  gl.viewport(0, 0, width, height);
  gl.useProgram(copy.program);
  gl.bindVertexArray(copy.vao);
  gl.bindTexture(gl.TEXTURE_2D, texture);
  gl.bindSampler(0, null);
  gl.uniform1i(copy.frame, 0);
  gl.drawArrays(gl.TRIANGLES, 0, 3);
  gl.bindSampler(0, sampler);
  gl.bindTexture(gl.TEXTURE_2D, bound);
  gl.activeTexture(saved.unit);
  gl.bindVertexArray(saved.vao);
  gl.useProgram(saved.program);
  gl.viewport(...saved.viewport);
  gl.colorMask(...saved.mask);
  for (const [cap, on] of saved.enabled) if (on) gl.enable(cap);
}
