// What the page does for wgpu's WebGL2 backend, which it takes when the
// browser has no WebGPU adapter. Steps 2 and 3 work around SwiftShader, the
// software rasteriser a browser runs WebGL2 on when there is no GPU, and
// apply only there; window.mapwright_webgl2 says what took effect, and
// `?webgl2=plain` in the address turns them off. A finished intel session
// (6 846 nodes) at 1280×800, three pairs: 28.8, 27.2, 29.8 ms a frame,
// against 41.4, 33.3, 48.6 ms plain; the screenshots byte-identical.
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
// 3. A present that does not flip by blitting. wgpu draws the frame into a
//    texture and presents it with a blitFramebuffer that flips it
//    vertically, which SwiftShader does slowly (four a frame at 1280×800:
//    65.7 ms, against 33.7 ms for four full-screen textured draws). That
//    one blit becomes such a draw, and the GL state it touches is restored.

const state = { opaque: false, shader: 0, present: 0 };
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
  presentByDrawing(gl);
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

function presentByDrawing(gl) {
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
    uniform int height;
    out vec4 color;
    void main() {
      ivec2 p = ivec2(gl_FragCoord.xy);
      color = texelFetch(frame, ivec2(p.x, height - 1 - p.y), 0);
    }`));
  gl.linkProgram(program);
  if (!gl.getProgramParameter(program, gl.LINK_STATUS)) return;
  const heightAt = gl.getUniformLocation(program, 'height');
  const frameAt = gl.getUniformLocation(program, 'frame');
  const vao = gl.createVertexArray();
  const blit = gl.blitFramebuffer.bind(gl);
  gl.blitFramebuffer = (sx0, sy0, sx1, sy1, dx0, dy0, dx1, dy1, mask, filter) => {
    const flipsToCanvas = mask === gl.COLOR_BUFFER_BIT && sx0 === 0 && sy1 === 0 && dx0 === 0 && dy0 === 0
      && sx1 === dx1 && sy0 === dy1 && gl.getParameter(gl.DRAW_FRAMEBUFFER_BINDING) === null;
    const source = flipsToCanvas && gl.getFramebufferAttachmentParameter(
      gl.READ_FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.FRAMEBUFFER_ATTACHMENT_OBJECT_NAME);
    if (!(source instanceof WebGLTexture)) {
      blit(sx0, sy0, sx1, sy1, dx0, dy0, dx1, dy1, mask, filter);
      return;
    }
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
    const texture = gl.getParameter(gl.TEXTURE_BINDING_2D);
    const sampler = gl.getParameter(gl.SAMPLER_BINDING);
    for (const [cap] of saved.enabled) gl.disable(cap);
    gl.colorMask(true, true, true, true);
    gl.viewport(0, 0, dx1, dy1);
    gl.useProgram(program);
    gl.bindVertexArray(vao);
    gl.bindTexture(gl.TEXTURE_2D, source);
    gl.bindSampler(0, null);
    gl.uniform1i(frameAt, 0);
    gl.uniform1i(heightAt, sy0);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
    gl.bindSampler(0, sampler);
    gl.bindTexture(gl.TEXTURE_2D, texture);
    gl.activeTexture(saved.unit);
    gl.bindVertexArray(saved.vao);
    gl.useProgram(saved.program);
    gl.viewport(...saved.viewport);
    gl.colorMask(...saved.mask);
    for (const [cap, on] of saved.enabled) if (on) gl.enable(cap);
    state.present += 1;
  };
}
