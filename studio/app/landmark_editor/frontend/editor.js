// Face Studio landmark editor: the photo with 68 draggable landmarks, speaking
// Streamlit's component protocol (postMessage, API version 1) directly, so it
// needs no library and no network.
//
// Arguments from Python (studio/app/landmark_editor/__init__.py):
//   image          : data URL of the photo (possibly downscaled)
//   photo_width, photo_height : the full photo's size, pixels; all points are in these pixels
//   landmarks      : [[x, y] * 68] points to edit (y down, centre of the top-left pixel at 0, 0)
//   fitted         : [[x, y] * 68] or null, the fitted model's landmarks (shown, not editable)
//   height (frame) : frame height in CSS pixels
// Shows the face zoomed first ("Whole photo" toggles). Sends back, on "Fit these landmarks": {landmarks: [[x, y] * 68], nonce: n}.
"use strict";

(function () {
  const NS = "http://www.w3.org/2000/svg";
  const svg = document.getElementById("stage");
  const fitButton = document.getElementById("fit");
  const resetButton = document.getElementById("reset");
  const zoomButton = document.getElementById("zoom");
  const status = document.getElementById("status");
  const state = { points: [], original: [], width: 1, height: 1, key: null, nonce: 0 };
  // What the end-to-end tests read.
  window.landmarkEditor = { renders: 0, moved: 0, points: state.points };

  function send(type, data) {
    window.parent.postMessage(Object.assign({ isStreamlitMessage: true, type: type }, data), "*");
  }

  function element(name, attributes) {
    const e = document.createElementNS(NS, name);
    for (const k in attributes) e.setAttribute(k, attributes[k]);
    return e;
  }

  function moved() {
    let n = 0;
    state.points.forEach((p, i) => {
      if (Math.abs(p[0] - state.original[i][0]) > 1e-6 || Math.abs(p[1] - state.original[i][1]) > 1e-6) n += 1;
    });
    return n;
  }

  function refresh() {
    const n = moved();
    window.landmarkEditor.moved = n;
    fitButton.disabled = n === 0;
    resetButton.disabled = n === 0;
    status.textContent = n ? `${n} point(s) moved: press "Fit these landmarks"` : "drag the green points; red: the fitted face";
  }

  function place(circle, i) {
    circle.setAttribute("cx", state.points[i][0]);
    circle.setAttribute("cy", state.points[i][1]);
    const o = state.original[i];
    circle.classList.toggle("moved", state.points[i][0] !== o[0] || state.points[i][1] !== o[1]);
  }

  function clamp(p) {
    return [Math.max(-0.5, Math.min(state.width - 0.5, p[0])), Math.max(-0.5, Math.min(state.height - 0.5, p[1]))];
  }

  function build(args, frameHeight) {
    state.width = args.photo_width;
    state.height = args.photo_height;
    state.original = args.landmarks.map((p) => [p[0], p[1]]);
    state.points.length = 0;
    args.landmarks.forEach((p) => state.points.push([p[0], p[1]]));
    while (svg.firstChild) svg.removeChild(svg.firstChild);
    // first the face, zoomed (its landmarks' box, 1.8 times, square where the photo allows)
    const lx = args.landmarks.map((p) => p[0]), ly = args.landmarks.map((p) => p[1]);
    const side = Math.min(1.8 * Math.max(Math.max(...lx) - Math.min(...lx), Math.max(...ly) - Math.min(...ly)),
                          state.width, state.height);
    const cx = (Math.max(...lx) + Math.min(...lx)) / 2, cy = (Math.max(...ly) + Math.min(...ly)) / 2;
    const x0 = Math.max(-0.5, Math.min(cx - side / 2, state.width - 0.5 - side));
    const y0 = Math.max(-0.5, Math.min(cy - side / 2, state.height - 0.5 - side));
    state.faceBox = `${x0} ${y0} ${side} ${side}`;
    state.wholeBox = `-0.5 -0.5 ${state.width} ${state.height}`;
    state.zoomed = true;
    svg.setAttribute("viewBox", state.faceBox);
    zoomButton.textContent = "Whole photo";
    svg.style.maxHeight = frameHeight + "px";
    svg.appendChild(element("image", { href: args.image, x: -0.5, y: -0.5, width: state.width, height: state.height }));
    // point size: a 90th of the landmarks' spread
    const xs = args.landmarks.map((p) => p[0]), ys = args.landmarks.map((p) => p[1]);
    const spread = Math.max(Math.max(...xs) - Math.min(...xs), Math.max(...ys) - Math.min(...ys), 10);
    const r = spread / 90;
    state.step = Math.max(spread / 300, 0.25);
    if (args.fitted) {
      args.fitted.forEach((p) => svg.appendChild(element("circle", { class: "fitted", cx: p[0], cy: p[1], r: r * 0.6 })));
    }
    state.circles = state.points.map((p, i) => {
      const c = element("circle", { class: "mark", r: r, tabindex: 0, "data-index": i,
                                    "aria-label": `landmark ${i}` });
      place(c, i);
      c.addEventListener("pointerdown", (e) => startDrag(e, c, i));
      c.addEventListener("keydown", (e) => nudge(e, c, i));
      svg.appendChild(c);
      return c;
    });
    refresh();
  }

  function toImage(e) {
    const m = svg.getScreenCTM().inverse();
    const p = new DOMPoint(e.clientX, e.clientY).matrixTransform(m);
    return [p.x, p.y];
  }

  let drag = null;
  function startDrag(e, circle, i) {
    e.preventDefault();
    const at = toImage(e);
    drag = { circle: circle, i: i, dx: state.points[i][0] - at[0], dy: state.points[i][1] - at[1] };
    circle.setPointerCapture(e.pointerId);
    circle.focus();
  }
  svg.addEventListener("pointermove", (e) => {
    if (!drag) return;
    const at = toImage(e);
    state.points[drag.i] = clamp([at[0] + drag.dx, at[1] + drag.dy]);
    place(drag.circle, drag.i);
    refresh();
  });
  svg.addEventListener("pointerup", () => { drag = null; });
  svg.addEventListener("pointercancel", () => { drag = null; });

  function nudge(e, circle, i) {
    const d = { ArrowLeft: [-1, 0], ArrowRight: [1, 0], ArrowUp: [0, -1], ArrowDown: [0, 1] }[e.key];
    if (!d) return;
    e.preventDefault();
    const step = state.step * (e.shiftKey ? 10 : 1);
    state.points[i] = clamp([state.points[i][0] + d[0] * step, state.points[i][1] + d[1] * step]);
    place(circle, i);
    refresh();
  }

  fitButton.addEventListener("click", () => {
    state.nonce += 1;
    status.textContent = "fitting…";
    send("streamlit:setComponentValue", { value: { landmarks: state.points, nonce: Date.now() * 1000 + state.nonce },
                                          dataType: "json" });
  });
  zoomButton.addEventListener("click", () => {
    state.zoomed = !state.zoomed;
    svg.setAttribute("viewBox", state.zoomed ? state.faceBox : state.wholeBox);
    zoomButton.textContent = state.zoomed ? "Whole photo" : "Zoom to the face";
    fitHeight();
  });
  resetButton.addEventListener("click", () => {
    state.original.forEach((p, i) => { state.points[i] = [p[0], p[1]]; place(state.circles[i], i); });
    refresh();
  });

  window.addEventListener("message", (event) => {
    if (!event.data || event.data.type !== "streamlit:render") return;
    const args = event.data.args;
    const frameHeight = args.height || 560;
    // a new photo or new landmarks: start over; the same ones again (a rerun): keep the user's moves
    const key = args.image.length + ":" + JSON.stringify(args.landmarks) + ":" + JSON.stringify(args.fitted);
    if (key !== state.key) {
      state.key = key;
      build(args, frameHeight);
    }
    fitHeight();
    window.landmarkEditor.renders += 1;
  });

  // the frame as tall as the photo (at the frame's width) and the buttons
  function fitHeight() {
    send("streamlit:setFrameHeight", { height: Math.ceil(document.body.scrollHeight) + 4 });
  }
  window.addEventListener("resize", fitHeight);

  send("streamlit:componentReady", { apiVersion: 1 });
})();
