// Face Studio 3D viewer: a small WebGL renderer for one face mesh, speaking
// Streamlit's component protocol (postMessage, API version 1) directly, so it
// needs no library and no network.
//
// Arguments from Python (studio/app/viewer/__init__.py):
//   positions, normals : bytes of float32 (V, 3), millimetres
//   colors             : bytes of uint8 (V, 3), sRGB
//   triangles          : bytes of uint16 (T, 3), 0-based vertex indices
//   topology           : string; triangles are re-uploaded only when it changes
//   center, radius     : framing of the head (mm)
//   height             : frame height in CSS pixels
//   revision           : increases with every new mesh (read by the browser tests)
"use strict";

(function () {
  const canvas = document.getElementById("view");
  const errorBox = document.getElementById("error");
  const state = { yaw: 0, pitch: 0, zoom: 1, center: [0, 0, 0], radius: 120, count: 0, topology: null };
  // What the end-to-end tests read: how many meshes arrived, and when the last was drawn.
  // drawnAt: epoch milliseconds (comparable across frames).
  window.faceViewer = { updates: 0, drawnAt: 0, revision: -1, vertices: 0 };

  function send(type, data) {
    window.parent.postMessage(Object.assign({ isStreamlitMessage: true, type: type }, data), "*");
  }

  const gl = canvas.getContext("webgl", { antialias: true, preserveDrawingBuffer: true });
  if (!gl) {
    errorBox.textContent = "This browser has no WebGL: the 3D view is off (the rendered picture still works).";
  }

  const vertexShader = `
    attribute vec3 position; attribute vec3 normal; attribute vec3 color;
    uniform mat4 modelView; uniform mat4 projection;
    varying vec3 vNormal; varying vec3 vColor; varying vec3 vEye;
    void main() {
      vec4 eye = modelView * vec4(position, 1.0);
      vNormal = (modelView * vec4(normal, 0.0)).xyz;  // rotation only: no inverse-transpose needed
      vColor = pow(color, vec3(2.2));      // sRGB to linear for lighting
      vEye = eye.xyz;
      gl_Position = projection * eye;
    }`;
  const fragmentShader = `
    precision mediump float;
    varying vec3 vNormal; varying vec3 vColor; varying vec3 vEye;
    void main() {
      vec3 n = normalize(vNormal);
      vec3 v = normalize(-vEye);
      if (dot(n, v) < 0.0) n = -n;  // open edges (lids, lips) seen from behind
      vec3 key = normalize(vec3(-0.4, 0.5, 0.8));
      vec3 fill = normalize(vec3(0.6, -0.1, 0.6));
      float diffuse = 0.78 * max(dot(n, key), 0.0) + 0.30 * max(dot(n, fill), 0.0) + 0.16;
      float spec = 0.10 * pow(max(dot(n, normalize(key + v)), 0.0), 24.0);
      vec3 c = vColor * diffuse + vec3(spec);
      gl_FragColor = vec4(pow(c, vec3(1.0 / 2.2)), 1.0);
    }`;

  let program = null;
  const buffers = {};
  const locations = {};

  function compile(kind, source) {
    const shader = gl.createShader(kind);
    gl.shaderSource(shader, source);
    gl.compileShader(shader);
    if (!gl.getShaderParameter(shader, gl.COMPILE_STATUS)) {
      throw new Error(gl.getShaderInfoLog(shader));
    }
    return shader;
  }

  function setup() {
    program = gl.createProgram();
    gl.attachShader(program, compile(gl.VERTEX_SHADER, vertexShader));
    gl.attachShader(program, compile(gl.FRAGMENT_SHADER, fragmentShader));
    gl.linkProgram(program);
    if (!gl.getProgramParameter(program, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(program));
    for (const name of ["position", "normal", "color"]) {
      locations[name] = gl.getAttribLocation(program, name);
      buffers[name] = gl.createBuffer();
    }
    locations.modelView = gl.getUniformLocation(program, "modelView");
    locations.projection = gl.getUniformLocation(program, "projection");
    buffers.index = gl.createBuffer();
    gl.enable(gl.DEPTH_TEST);
  }

  // --- column-major 4x4 matrices -------------------------------------------
  function multiply(a, b) {
    const out = new Float32Array(16);
    for (let c = 0; c < 4; c++) {
      for (let r = 0; r < 4; r++) {
        let s = 0;
        for (let k = 0; k < 4; k++) s += a[k * 4 + r] * b[c * 4 + k];
        out[c * 4 + r] = s;
      }
    }
    return out;
  }
  function translation(x, y, z) {
    return new Float32Array([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, x, y, z, 1]);
  }
  function rotationX(t) {
    const c = Math.cos(t), s = Math.sin(t);
    return new Float32Array([1, 0, 0, 0, 0, c, s, 0, 0, -s, c, 0, 0, 0, 0, 1]);
  }
  function rotationY(t) {
    const c = Math.cos(t), s = Math.sin(t);
    return new Float32Array([c, 0, -s, 0, 0, 1, 0, 0, s, 0, c, 0, 0, 0, 0, 1]);
  }
  function perspective(fovy, aspect, near, far) {
    const f = 1 / Math.tan(fovy / 2), d = near - far;
    return new Float32Array([f / aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) / d, -1, 0, 0, 2 * far * near / d, 0]);
  }

  function draw() {
    if (!gl || !state.count) return;
    const dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(canvas.clientWidth * dpr));
    const h = Math.max(1, Math.round(canvas.clientHeight * dpr));
    if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
    gl.viewport(0, 0, w, h);
    gl.clearColor(0.925, 0.918, 0.902, 1);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    const fov = 30 * Math.PI / 180;
    // fit the head in the narrower of the two directions
    const half = Math.atan(Math.tan(fov / 2) * Math.min(1, w / h));
    const distance = state.radius / Math.sin(half) * state.zoom;
    const c = state.center;
    const modelView = multiply(translation(0, 0, -distance),
      multiply(rotationX(state.pitch), multiply(rotationY(state.yaw), translation(-c[0], -c[1], -c[2]))));
    gl.useProgram(program);
    gl.uniformMatrix4fv(locations.modelView, false, modelView);
    gl.uniformMatrix4fv(locations.projection, false,
      perspective(fov, w / h, Math.max(1, distance - 3 * state.radius), distance + 3 * state.radius));
    for (const [name, size, type, normalized] of [["position", 3, gl.FLOAT, false], ["normal", 3, gl.FLOAT, false],
                                                  ["color", 3, gl.UNSIGNED_BYTE, true]]) {
      gl.bindBuffer(gl.ARRAY_BUFFER, buffers[name]);
      gl.enableVertexAttribArray(locations[name]);
      gl.vertexAttribPointer(locations[name], size, type, normalized, 0, 0);
    }
    gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, buffers.index);
    gl.drawElements(gl.TRIANGLES, state.count, gl.UNSIGNED_SHORT, 0);
    window.faceViewer.drawnAt = performance.timeOrigin + performance.now();
  }

  let pending = false;
  function redraw() {
    if (pending) return;
    pending = true;
    requestAnimationFrame(() => { pending = false; draw(); });
  }

  function bytes(value) {
    // Streamlit hands bytes arguments over as Uint8Array (or an ArrayBuffer).
    if (value instanceof Uint8Array) return value;
    if (value instanceof ArrayBuffer) return new Uint8Array(value);
    throw new Error("the 3D view got no mesh data");
  }
  function view(array, Type) {
    const b = bytes(array);
    const copy = b.byteOffset % Type.BYTES_PER_ELEMENT ? b.slice() : b;  // typed views need alignment
    return new Type(copy.buffer, copy.byteOffset, copy.byteLength / Type.BYTES_PER_ELEMENT);
  }

  function update(args) {
    canvas.style.height = (args.height || 420) + "px";
    send("streamlit:setFrameHeight", { height: (args.height || 420) + 24 });
    if (!gl) return;
    if (!program) setup();
    gl.bindBuffer(gl.ARRAY_BUFFER, buffers.position);
    gl.bufferData(gl.ARRAY_BUFFER, view(args.positions, Float32Array), gl.DYNAMIC_DRAW);
    gl.bindBuffer(gl.ARRAY_BUFFER, buffers.normal);
    gl.bufferData(gl.ARRAY_BUFFER, view(args.normals, Float32Array), gl.DYNAMIC_DRAW);
    gl.bindBuffer(gl.ARRAY_BUFFER, buffers.color);
    gl.bufferData(gl.ARRAY_BUFFER, bytes(args.colors), gl.DYNAMIC_DRAW);
    if (args.topology !== state.topology) {
      const index = view(args.triangles, Uint16Array);
      gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, buffers.index);
      gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, index, gl.STATIC_DRAW);
      state.count = index.length;
      state.topology = args.topology;
    }
    state.center = args.center;
    state.radius = args.radius;
    window.faceViewer.vertices = view(args.positions, Float32Array).length / 3;
    draw();
    window.faceViewer.updates += 1;
    window.faceViewer.revision = args.revision;
  }

  window.addEventListener("message", (event) => {
    if (!event.data || event.data.type !== "streamlit:render") return;
    try {
      errorBox.textContent = "";
      update(event.data.args);
    } catch (err) {
      errorBox.textContent = "3D view: " + err.message;
    }
  });

  // --- orbit: drag to turn, wheel to zoom, double-click to reset -----------
  let drag = null;
  canvas.addEventListener("pointerdown", (e) => {
    drag = { x: e.clientX, y: e.clientY };
    canvas.setPointerCapture(e.pointerId);
  });
  canvas.addEventListener("pointermove", (e) => {
    if (!drag) return;
    state.yaw += (e.clientX - drag.x) * 0.01;
    state.pitch = Math.max(-1.4, Math.min(1.4, state.pitch + (e.clientY - drag.y) * 0.01));
    drag = { x: e.clientX, y: e.clientY };
    redraw();
  });
  canvas.addEventListener("pointerup", () => { drag = null; });
  canvas.addEventListener("wheel", (e) => {
    e.preventDefault();
    state.zoom = Math.max(0.35, Math.min(3, state.zoom * Math.exp(e.deltaY * 0.001)));
    redraw();
  }, { passive: false });
  canvas.addEventListener("dblclick", () => { state.yaw = 0; state.pitch = 0; state.zoom = 1; redraw(); });
  window.addEventListener("resize", redraw);

  send("streamlit:componentReady", { apiVersion: 1 });
})();
