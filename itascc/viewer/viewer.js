// itascc view: the task in 3D. The kinematics are the compiler's (see itascc/viewer/__init__.py):
// Pinocchio's joint placements and axes composed here in double precision, the spec's frames
// and loops as expression trees, the loops closed by Gauss-Newton. No network: everything
// this page needs is inlined.
"use strict";
(function () {
  const D = JSON.parse(document.getElementById("itascc-data").textContent);

  // ------------------------------------------------------------ 4x4 transforms, row-major
  const I4 = () => [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1];
  function mul(a, b) {
    const c = new Array(16);
    for (let i = 0; i < 4; i++) {
      for (let j = 0; j < 4; j++) {
        c[4 * i + j] = a[4 * i] * b[j] + a[4 * i + 1] * b[4 + j] + a[4 * i + 2] * b[8 + j] +
          a[4 * i + 3] * b[12 + j];
      }
    }
    return c;
  }
  function inv(T) {
    const R = [T[0], T[1], T[2], T[4], T[5], T[6], T[8], T[9], T[10]];
    const p = [T[3], T[7], T[11]];
    const o = I4();
    for (let i = 0; i < 3; i++) {
      for (let j = 0; j < 3; j++) o[4 * i + j] = R[3 * j + i];
      o[4 * i + 3] = -(R[i] * p[0] + R[3 + i] * p[1] + R[6 + i] * p[2]);
    }
    return o;
  }
  function rot(i, a) {  // about principal axis i, as itascc.se3.rot
    const T = I4(), c = Math.cos(a), s = Math.sin(a), j = (i + 1) % 3, k = (i + 2) % 3;
    T[4 * j + j] = c; T[4 * j + k] = -s; T[4 * k + j] = s; T[4 * k + k] = c;
    return T;
  }
  function trans(i, d) { const T = I4(); T[4 * i + 3] = d; return T; }
  function rotAxis(a, ang) {  // Rodrigues, as itascc.se3.rot_axis
    for (let i = 0; i < 3; i++) if (Math.abs(a[i] - 1) < 1e-12 && Math.abs(a[(i + 1) % 3]) < 1e-12 &&
      Math.abs(a[(i + 2) % 3]) < 1e-12) return rot(i, ang);
    const c = Math.cos(ang), s = Math.sin(ang), t = 1 - c, [x, y, z] = a;
    return [t * x * x + c, t * x * y - s * z, t * x * z + s * y, 0,
      t * x * y + s * z, t * y * y + c, t * y * z - s * x, 0,
      t * x * z - s * y, t * y * z + s * x, t * z * z + c, 0, 0, 0, 0, 1];
  }
  function transAxis(a, d) { const T = I4(); T[3] = a[0] * d; T[7] = a[1] * d; T[11] = a[2] * d; return T; }

  // ------------------------------------------------------------ the spec's expressions
  const FN = {
    sin: Math.sin, cos: Math.cos, tan: Math.tan, asin: Math.asin, acos: Math.acos,
    atan: Math.atan, sinh: Math.sinh, cosh: Math.cosh, tanh: Math.tanh, exp: Math.exp,
    log: Math.log, sqrt: Math.sqrt, abs: Math.abs, atan2: Math.atan2, min: Math.min,
    max: Math.max, hypot: (a, b) => Math.sqrt(a * a + b * b),
  };
  function ev(n, env) {
    switch (n[0]) {
      case "n": return n[1];
      case "v": return env[n[1]];
      case "u": return -ev(n[1], env);
      case "c": return FN[n[1]].apply(null, n[2].map((a) => ev(a, env)));
      default: {
        const a = ev(n[2], env), b = ev(n[3], env);
        switch (n[1]) {
          case "+": return a + b; case "-": return a - b; case "*": return a * b;
          case "/": return a / b; default: return Math.pow(a, b);
        }
      }
    }
  }
  function motionT(m, env) {
    const x = ev(m.amount, env);
    if (m.kind === "contour") {
      const p = m.start;
      return mul(mul(mul(trans(0, p[0]), trans(1, p[1])), rot(2, p[2])), trans(0, x));
    }
    const axis = "xyz".indexOf(m.kind[1]);
    return m.kind[0] === "t" ? trans(axis, x) : rot(axis, x);
  }
  function chain(ms, env) { let T = I4(); for (const m of ms) T = mul(T, motionT(m, env)); return T; }
  function subT(s, env) { const T = chain(s.motions, env); return s.inverse ? inv(T) : T; }

  // ------------------------------------------------------------ forward kinematics
  function robotLinks(r, q) {  // world pose of every link of robot r
    const oMi = [];
    for (let k = 0; k < r.joints.length; k++) {
      const j = r.joints[k];
      const qi = j.qi >= 0 ? q[j.qi] : 0;
      let M = j.type === "r" ? rotAxis(j.axis, qi) : j.type === "p" ? transAxis(j.axis, qi) : I4();
      M = mul(j.M, M);
      oMi.push(j.parent >= 0 ? mul(oMi[j.parent], M) : M);
    }
    const out = {};
    for (const l of r.links) out[l.name] = mul(r.base, l.joint >= 0 ? mul(oMi[l.joint], l.M) : l.M);
    return out;
  }
  function envOf(u, chiF) {
    const env = Object.assign({}, D.constants);
    D.u_names.forEach((n, i) => { env[n] = u[i]; });
    if (chiF) D.f_names.forEach((n, i) => { env[n] = chiF[i]; });
    return env;
  }
  // world poses of the tree: world, robot bases, every link ("robot/link"), the spec's frames
  function treePoses(q, u) {
    const P = { world: I4() }, env = envOf(u);
    for (const r of D.robots) {
      P[r.name] = r.base.slice();
      const L = robotLinks(r, q);
      for (const n in L) P[r.name + "/" + n] = L[n];
    }
    const byName = {};
    D.frames.forEach((f) => { byName[f.name] = f; });
    const get = (n) => {
      if (P[n]) return P[n];
      const f = byName[n];
      P[n] = mul(get(f.parent), mul(f.T, chain(f.motions, env)));
      return P[n];
    };
    D.frames.forEach((f) => get(f.name));
    return P;
  }
  // the loop-closure residual of itascc.se3.closure_residual, of T_left against T_right
  function residual(Tl, Tr) {
    const E = mul(inv(Tr), Tl);
    const s = Math.sqrt(Math.max(1 + E[0] + E[5] + E[10], 1e-12));
    return [E[3], E[7], E[11], (E[9] - E[6]) / s, (E[2] - E[8]) / s, (E[4] - E[1]) / s];
  }
  function loopChain(lp, P, env) {
    const T1 = lp.f1 ? mul(inv(P[lp.o1]), P[lp.f1]) : subT(lp.sub[0], env);
    const T2 = subT(lp.sub[1], env);
    const T3 = lp.f2 ? mul(inv(P[lp.f2]), P[lp.o2]) : subT(lp.sub[2], env);
    return [T1, T2, T3];
  }
  function solve6(A, b) {  // Gaussian elimination, partial pivoting
    const n = b.length, M = A.map((row, i) => row.concat([b[i]]));
    for (let c = 0; c < n; c++) {
      let p = c;
      for (let r = c + 1; r < n; r++) if (Math.abs(M[r][c]) > Math.abs(M[p][c])) p = r;
      [M[c], M[p]] = [M[p], M[c]];
      if (Math.abs(M[c][c]) < 1e-300) return null;
      for (let r = c + 1; r < n; r++) {
        const f = M[r][c] / M[c][c];
        for (let k = c; k <= n; k++) M[r][k] -= f * M[c][k];
      }
    }
    const x = new Array(n).fill(0);
    for (let r = n - 1; r >= 0; r--) {
      let s = M[r][n];
      for (let k = r + 1; k < n; k++) s -= M[r][k] * x[k];
      x[r] = s / M[r][r];
    }
    return x;
  }
  // Gauss-Newton on each loop's six feature coordinates (finite-difference Jacobian)
  function closeLoops(q, u, chiF0) {
    const P = treePoses(q, u), chiF = chiF0.slice(), status = {};
    for (const lp of D.loops) {
      const idx = lp.features;
      const r = (x) => {
        const c = chiF.slice(); idx.forEach((k, i) => { c[k] = x[i]; });
        const [T1, T2, T3] = loopChain(lp, P, envOf(u, c));
        return residual(mul(P[lp.o1], mul(T1, mul(T2, T3))), P[lp.o2]);
      };
      let x = idx.map((k) => chiF[k]), res = r(x), nr = Math.max(...res.map(Math.abs)), it = 0;
      for (; it < 60 && nr > 1e-14; it++) {
        const J = [[], [], [], [], [], []];
        for (let c = 0; c < 6; c++) {
          const h = 1e-6 * Math.max(1, Math.abs(x[c]));
          const xp = x.slice(), xm = x.slice(); xp[c] += h; xm[c] -= h;
          const rp = r(xp), rm = r(xm);
          for (let i = 0; i < 6; i++) J[i][c] = (rp[i] - rm[i]) / (2 * h);
        }
        const dx = solve6(J, res);
        if (!dx) break;
        let step = 1, xn, rn, nn;
        for (let ls = 0; ls < 12; ls++, step /= 2) {  // halve a step that does not help
          xn = x.map((v, i) => v - step * dx[i]); rn = r(xn); nn = Math.max(...rn.map(Math.abs));
          if (nn < nr || nn < 1e-13) break;
        }
        if (!(nn < nr)) break;
        x = xn; res = rn; nr = nn;
      }
      idx.forEach((k, i) => { chiF[k] = x[i]; });
      status[lp.name] = { residual: nr, iterations: it, closed: nr < 1e-9 };
    }
    return { chiF, status, P };
  }
  // every drawn frame's world pose: the tree's and each loop's f1, f2
  function framePoses(q, u, chiF) {
    const P = treePoses(q, u), env = envOf(u, chiF), out = {};
    for (const n of frameNames) if (P[n]) out[n] = P[n];
    for (const lp of D.loops) {
      const [T1, T2] = loopChain(lp, P, env);
      const f1 = mul(P[lp.o1], T1);
      if (!lp.f1) out[lp.name + ".f1"] = f1;
      if (!lp.f2) out[lp.name + ".f2"] = mul(f1, T2);
    }
    return out;
  }
  const frameNames = ["world"].concat(D.robots.map((r) => r.name), D.links_used,
    D.frames.map((f) => f.name));
  const featureFrames = [];
  for (const lp of D.loops) {
    if (!lp.f1) featureFrames.push(lp.name + ".f1");
    if (!lp.f2) featureFrames.push(lp.name + ".f2");
  }
  const allFrames = frameNames.concat(featureFrames);

  // ------------------------------------------------------------ state and the API for tests
  const state = { q: D.q_nominal.slice(), u: D.u0.slice(), chiF: D.chi_f0.slice(), status: {} };
  const api = {
    data: D, frames: allFrames, loops: D.loops.map((l) => l.name), state,
    treePoses, closeLoops, framePoses, robotLinks, ready: false, renders: 0, webgl: false,
  };
  window.itascc = api;

  // ------------------------------------------------------------ the side panel
  const el = (tag, attrs, text) => {
    const e = document.createElement(tag);
    for (const k in attrs || {}) e.setAttribute(k, attrs[k]);
    if (text !== undefined) e.textContent = text;
    return e;
  };
  document.getElementById("title").textContent = "task " + D.task;
  document.getElementById("file").textContent = D.file;
  const fmt = (v) => (Math.abs(v) < 1e-12 ? "0" : v.toFixed(Math.abs(v) >= 10 ? 2 : 4));
  function slider(parent, id, label, lo, hi, value, onInput) {
    const row = el("div", { class: "slider" });
    const s = el("input", { type: "range", id, min: lo, max: hi, step: "any", value });
    const v = el("span", { class: "v" }, fmt(value));
    row.append(el("label", { for: id, title: label }, label), s, v);
    s.addEventListener("input", () => { v.textContent = fmt(+s.value); onInput(+s.value); });
    parent.append(row);
    return { input: s, show: (x) => { s.value = x; v.textContent = fmt(x); } };
  }
  const jointSliders = D.q_names.map((n, i) => slider(document.getElementById("joints"),
    "q" + i, n, D.q_limits[i][0], D.q_limits[i][1], D.q_nominal[i],
    (x) => { state.q[i] = x; update(); }));
  const uBox = document.getElementById("uncertainty");
  if (!D.u_names.length) uBox.textContent = "none";
  const uSliders = D.u_names.map((n, i) => {
    const s = Math.max(3 * (D.u_sigma[i] || 0), 1e-3), m = D.u0[i];
    return slider(uBox, "u" + i, n, m - s, m + s, m, (x) => { state.u[i] = x; update(); });
  });
  const loopBox = document.getElementById("loops");
  const loopStatus = {};
  for (const lp of D.loops) {
    const row = el("div");
    const sw = el("span", { style: `display:inline-block;width:14px;height:8px;background:${lp.colour};margin-right:6px` });
    const st = el("span");
    row.append(sw, el("b", {}, lp.name + ": "),
      el("span", {}, `${lp.o1} \u2192 ${lp.f1 || lp.name + ".f1"} \u2192 ${lp.f2 || lp.name + ".f2"} \u2192 ${lp.o2}  `), st);
    loopBox.append(row);
    loopStatus[lp.name] = st;
  }
  // the check report: the DOF budget and the rank per loop, then its text
  const rep = D.report, chk = document.getElementById("check");
  const free = rep.dof - rep.primary;
  chk.append(el("div", {}, `${rep.dof} joints, ${rep.primary} primary rows (${rep.inequality} inequality, ` +
    `${rep.velocity_only} velocity only), ${rep.secondary} secondary: ` +
    (free >= 0 ? `${free} degrees of freedom left to lower levels` : "over-constrained")));
  const lt = el("table");
  lt.append(el("tr")); lt.lastChild.append(el("th", {}, "loop"), el("th", {}, "rank J_f"),
    el("th", {}, "sigma_min"), el("th", {}, "features"), el("th", {}, "uncertainty"));
  for (const name in rep.loops) {
    const l = rep.loops[name], tr = el("tr");
    tr.append(el("td", {}, name), el("td", { class: l.full_rank ? "ok" : "bad" }, `${l.rank}/6`),
      el("td", {}, Math.min(...l.singular_values).toPrecision(3)), el("td", {}, l.features.join(" ")),
      el("td", {}, l.uncertainty.join(" ") || "-"));
    lt.append(tr);
  }
  chk.append(lt, el("pre", {}, D.report_text));
  const ct = el("table");
  ct.append(el("tr"));
  ["output", "expression", "desired", "level", "gain", "weight"].forEach((h) => ct.lastChild.append(el("th", {}, h)));
  for (const c of D.constraints) {
    const tr = el("tr");
    [c.output, c.expr, c.target, c.level, c.gain, c.weight].forEach((v) => tr.append(el("td", {}, String(v))));
    ct.append(tr);
  }
  document.getElementById("constraints").append(ct);

  // ------------------------------------------------------------ the 3D scene
  const T = window.THREE, view = document.getElementById("view"), tip = document.getElementById("tip");
  let renderer = null;
  try {
    renderer = new T.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
    api.webgl = true;
  } catch (e) {
    view.append(el("div", { id: "nogl" }, "WebGL is not available: the 3D view is off (" + e.message + ")"));
  }
  const scene = new T.Scene();
  scene.background = new T.Color(0xe9edf2);
  const camera = new T.PerspectiveCamera(45, 1, 0.01, 100);
  camera.up.set(0, 0, 1);
  scene.add(new T.HemisphereLight(0xffffff, 0x667788, 2.2));
  const sun = new T.DirectionalLight(0xffffff, 1.6); sun.position.set(2, -3, 5); scene.add(sun);
  const grid = new T.GridHelper(6, 30, 0x99a0aa, 0xc8ccd2); grid.rotation.x = Math.PI / 2; scene.add(grid);
  let controls = null;
  if (renderer) {
    view.prepend(renderer.domElement);
    controls = new T.OrbitControls(camera, renderer.domElement);
    controls.addEventListener("change", render);
  }
  const m4 = (A) => new T.Matrix4().set(...A);
  const fixed = (o) => { o.matrixAutoUpdate = false; return o; };

  // robots: a group per link, its visuals inside
  const meshGeom = D.meshes.map((m) => {
    const bin = Uint8Array.from(atob(m.b64), (c) => c.charCodeAt(0));
    if (m.format === "stl") return new T.STLLoader().parse(bin.buffer);
    const obj = new T.OBJLoader().parse(new TextDecoder().decode(bin));
    let g = null;
    obj.traverse((o) => { if (!g && o.isMesh) g = o.geometry; });
    return g;
  });
  const linkGroups = [];
  const robotColours = [0xb0b8c4, 0xc4b8a8, 0xa8c4b0, 0xc0a8c4];
  D.robots.forEach((r, ri) => {
    for (const l of r.links) {
      const g = fixed(new T.Group());
      for (const v of l.visuals) {
        let geo = null;
        const gm = v.geom;
        if (gm.type === "box") geo = new T.BoxGeometry(...gm.size);
        else if (gm.type === "sphere") geo = new T.SphereGeometry(gm.radius, 20, 14);
        else if (gm.type === "cylinder") {
          geo = new T.CylinderGeometry(gm.radius, gm.radius, gm.length, 24);
          geo.rotateX(Math.PI / 2);  // URDF cylinders lie along z
        } else if (gm.type === "mesh" && meshGeom[gm.mesh]) {
          geo = meshGeom[gm.mesh].clone(); geo.scale(...gm.scale);
          if (!geo.attributes.normal) geo.computeVertexNormals();
        }
        if (!geo) continue;
        const col = v.rgba ? new T.Color(v.rgba[0], v.rgba[1], v.rgba[2]) : new T.Color(robotColours[ri % 4]);
        const mat = new T.MeshStandardMaterial({ color: col, roughness: 0.6, metalness: 0.1,
          transparent: true, opacity: 0.85 });
        const mesh = fixed(new T.Mesh(geo, mat));
        mesh.matrix.copy(m4(v.T));
        g.add(mesh);
      }
      if (g.children.length) { scene.add(g); linkGroups.push({ key: r.name + "/" + l.name, g }); }
    }
  });

  // frames: a triad, a pick sphere, a label
  const triads = {};
  const axisMat = [0xe53935, 0x43a047, 0x1e63d6].map((c) => new T.LineBasicMaterial({ color: c }));
  const loopOf = {};
  D.loops.forEach((lp) => { loopOf[lp.name + ".f1"] = lp; loopOf[lp.name + ".f2"] = lp; });
  for (const n of allFrames) {
    const feature = !!loopOf[n], L = n === "world" ? 0.3 : feature ? 0.05 : 0.1;
    const g = fixed(new T.Group());
    [[L, 0, 0], [0, L, 0], [0, 0, L]].forEach((p, i) => {
      const geo = new T.BufferGeometry().setFromPoints([new T.Vector3(), new T.Vector3(...p)]);
      g.add(new T.Line(geo, axisMat[i]));
    });
    const pick = new T.Mesh(new T.SphereGeometry(feature ? 0.012 : 0.018, 10, 8),
      new T.MeshBasicMaterial({ color: feature ? loopOf[n].colour : 0x333333 }));
    pick.userData.frame = n;
    g.add(pick);
    scene.add(g);
    const label = el("div", { class: "frame-label" + (feature ? " feature" : ""), "data-frame": n }, n);
    if (feature) label.style.background = loopOf[n].colour;
    label.addEventListener("mouseenter", (e) => showTip(n, e));
    label.addEventListener("mouseleave", () => { tip.style.display = "none"; });
    view.append(label);
    triads[n] = { g, pick, label };
  }
  // loops: a coloured tube o1 -> f1 -> f2 -> o2
  const loopSegs = {};
  const cyl = new T.CylinderGeometry(1, 1, 1, 8); cyl.translate(0, 0.5, 0);
  for (const lp of D.loops) {
    const mat = new T.MeshBasicMaterial({ color: lp.colour });
    loopSegs[lp.name] = [0, 1, 2].map(() => { const m = fixed(new T.Mesh(cyl, mat)); scene.add(m); return m; });
  }
  const legend = document.getElementById("legend");
  legend.innerHTML = "";
  D.loops.forEach((lp) => legend.append(el("span", { class: "sw", style: "background:" + lp.colour }),
    el("span", { style: "margin-right:10px" }, "loop " + lp.name)));
  function segment(mesh, a, b, r) {
    const d = new T.Vector3().subVectors(b, a), len = d.length();
    mesh.visible = len > 1e-6;
    if (!mesh.visible) return;
    const qn = new T.Quaternion().setFromUnitVectors(new T.Vector3(0, 1, 0), d.clone().normalize());
    mesh.matrix.compose(a, qn, new T.Vector3(r, len, r));
  }
  const origin = (A) => new T.Vector3(A[3], A[7], A[11]);

  // the log: time slider, true contact trail, probe path, persons
  const LOG = D.log || null;
  const extras = [];
  if (LOG) setupLog();

  function rpy(A) {
    return [Math.atan2(A[9], A[10]), Math.atan2(-A[8], Math.hypot(A[0], A[4])), Math.atan2(A[4], A[0])];
  }
  function poseText(n) {
    const A = api.poses[n];
    if (!A) return n;
    const r = rpy(A);
    return `${n}\nxyz ${[A[3], A[7], A[11]].map((v) => v.toFixed(4)).join(" ")} m\n` +
      `rpy ${r.map((v) => v.toFixed(4)).join(" ")} rad`;
  }
  function showTip(n, e) {
    tip.textContent = poseText(n);
    const b = view.getBoundingClientRect();
    tip.style.left = (e.clientX - b.left + 12) + "px"; tip.style.top = (e.clientY - b.top + 12) + "px";
    tip.style.display = "block";
    api.hovered = n;
  }
  const ray = new T.Raycaster(), mouse = new T.Vector2();
  view.addEventListener("mousemove", (e) => {
    if (!renderer || e.target !== renderer.domElement) return;
    const b = renderer.domElement.getBoundingClientRect();
    mouse.set(((e.clientX - b.left) / b.width) * 2 - 1, -((e.clientY - b.top) / b.height) * 2 + 1);
    ray.setFromCamera(mouse, camera);
    const hit = ray.intersectObjects(Object.values(triads).map((t) => t.pick), false)[0];
    if (hit) showTip(hit.object.userData.frame, e); else tip.style.display = "none";
  });

  function update() {
    const res = closeLoops(state.q, state.u, state.chiF);
    state.chiF = res.chiF; state.status = res.status;
    const P = res.P, F = framePoses(state.q, state.u, state.chiF);
    api.poses = F;
    for (const { key, g } of linkGroups) g.matrix.copy(m4(P[key]));
    for (const n in triads) if (F[n]) triads[n].g.matrix.copy(m4(F[n]));
    for (const lp of D.loops) {
      const pts = [P[lp.o1], F[lp.f1 || lp.name + ".f1"], F[lp.f2 || lp.name + ".f2"], P[lp.o2]].map(origin);
      loopSegs[lp.name].forEach((m, i) => segment(m, pts[i], pts[i + 1], 0.006));
      const st = state.status[lp.name];
      loopStatus[lp.name].textContent = st.closed ? "closed" : `not closed (residual ${st.residual.toExponential(1)})`;
      loopStatus[lp.name].className = st.closed ? "ok" : "bad";
    }
    for (const x of extras) x(P, F);
    render();
  }
  function render() {
    if (!renderer) return;
    renderer.render(scene, camera);
    api.renders++;
    const b = view.getBoundingClientRect(), v = new T.Vector3(), placed = [];
    for (const n in triads) {  // labels at their frames, pushed down where they would overlap
      const A = api.poses && api.poses[n];
      const lab = triads[n].label;
      if (!A) { lab.style.display = "none"; continue; }
      v.set(A[3], A[7], A[11]).project(camera);
      const vis = v.z < 1 && Math.abs(v.x) <= 1 && Math.abs(v.y) <= 1;
      lab.style.display = vis ? "block" : "none";
      if (!vis) continue;
      const x = (v.x + 1) / 2 * b.width, w = lab.offsetWidth || 40, h = lab.offsetHeight || 14;
      let y = (1 - v.y) / 2 * b.height;
      for (let k = 0; k < 12; k++) {
        const hit = placed.find((r) => x < r.x + r.w && r.x < x + w && y - h / 2 < r.y + r.h / 2 &&
          r.y - r.h / 2 < y + h / 2);
        if (!hit) break;
        y = hit.y + hit.h + 1;
      }
      placed.push({ x, y, w, h });
      lab.style.left = x.toFixed(1) + "px";
      lab.style.top = y.toFixed(1) + "px";
    }
  }
  function resize() {
    if (!renderer) return;
    const b = view.getBoundingClientRect();
    renderer.setSize(b.width, b.height); camera.aspect = b.width / Math.max(b.height, 1);
    camera.updateProjectionMatrix(); render();
  }
  // the camera: all frames in view
  function frameAll() {  // the robots in the middle, the other frames in view
    const box = new T.Box3(), rb = new T.Box3();
    for (const n in api.poses) if (n !== "world") box.expandByPoint(origin(api.poses[n]));
    for (const { g } of linkGroups) rb.expandByPoint(new T.Vector3().setFromMatrixPosition(g.matrix));
    if (rb.isEmpty()) rb.copy(box);
    box.union(rb);
    const c = box.getCenter(new T.Vector3());
    const r = Math.max(0.5 * box.getSize(new T.Vector3()).length(), 0.4);
    const d = 1.0 * r / Math.tan((camera.fov / 2) * Math.PI / 180);
    const dir = new T.Vector3(0.3, -1, 0.45).normalize();  // from the front, a little above
    camera.position.copy(c).addScaledVector(dir, d);
    camera.lookAt(c);
    if (controls) { controls.target.copy(c); controls.update(); }
  }

  function setupLog() {
    const box = document.getElementById("time");
    box.append(el("h2", {}, "Replay: " + LOG.file));
    const n = LOG.t.length;
    let k = 0, playing = null;
    const play = el("button", {}, "play");
    const ts = slider(box, "time-slider", "t (s)", LOG.t[0], LOG.t[n - 1], LOG.t[0], (x) => seek(x));
    box.append(play);
    function at(i) {
      k = i;
      state.q = LOG.q[i].slice();
      if (LOG.chi_u) state.u = LOG.chi_u[i].slice();
      jointSliders.forEach((s, j) => s.show(state.q[j]));
      uSliders.forEach((s, j) => s.show(state.u[j]));
      update();
    }
    function seek(t) {
      let i = 0;
      while (i < n - 1 && LOG.t[i + 1] <= t) i++;
      at(i);
    }
    play.addEventListener("click", () => {
      if (playing) { clearInterval(playing); playing = null; play.textContent = "play"; return; }
      play.textContent = "pause";
      playing = setInterval(() => { const i = (k + 1) % n; ts.show(LOG.t[i]); at(i); }, 40);
    });
    api.seek = (i) => { ts.show(LOG.t[i]); at(i); };
    // the true contact trail in the plate's frame (o1 of the contour loop), and the path of
    // that loop's o2 in the same frame, from the logged joints
    const cf = LOG.contact_frame;
    if (LOG.contact && cf) {
      const lp = D.loops.find((l) => l.o1 === cf);
      const trail = fixed(new T.Group());
      const pts = LOG.contact.map((p) => new T.Vector3(p[0], p[1], 0));
      trail.add(new T.Line(new T.BufferGeometry().setFromPoints(pts), new T.LineBasicMaterial({ color: 0x000000 })));
      const probe = [];
      for (let i = 0; i < n; i++) {
        const P = treePoses(LOG.q[i], LOG.chi_u ? LOG.chi_u[i] : D.u0);
        probe.push(origin(mul(inv(P[cf]), P[lp.o2])));
      }
      trail.add(new T.Line(new T.BufferGeometry().setFromPoints(probe), new T.LineBasicMaterial({ color: lp.colour })));
      const dot = new T.Mesh(new T.SphereGeometry(0.006, 10, 8), new T.MeshBasicMaterial({ color: 0x000000 }));
      trail.add(dot);
      scene.add(trail);
      extras.push((P) => { trail.matrix.copy(m4(P[cf])); dot.position.copy(pts[k]); dot.updateMatrix(); });
      legend.append(el("span", { class: "sw", style: "background:#000" }), el("span", { style: "margin-right:10px" }, "true contact (log)"),
        el("span", { class: "sw", style: "background:" + lp.colour }), el("span", {}, lp.o2 + " path in " + cf + " (logged q)"));
    }
    const persons = Object.keys(LOG.persons || {});
    persons.forEach((who, pi) => {
      const xy = LOG.persons[who];
      const body = new T.Mesh(new T.CylinderGeometry(0.18, 0.18, 1.7, 16).rotateX(Math.PI / 2).translate(0, 0, 0.85),
        new T.MeshStandardMaterial({ color: [0xd08040, 0x4080d0, 0x60a060, 0xa060a0][pi % 4], transparent: true, opacity: 0.7 }));
      body.name = "person:" + who;
      scene.add(body);
      const path = new T.Line(new T.BufferGeometry().setFromPoints(xy.map((p) => new T.Vector3(p[0], p[1], 0.005))),
        new T.LineDashedMaterial({ color: 0x555555, dashSize: 0.05, gapSize: 0.05 }));
      path.computeLineDistances();
      scene.add(path);
      const lab = el("div", { class: "frame-label", "data-person": who }, who + " (true)");
      view.append(lab);
      extras.push((P, F) => {
        body.position.set(xy[k][0], xy[k][1], 0);
        F["person:" + who] = [1, 0, 0, xy[k][0], 0, 1, 0, xy[k][1], 0, 0, 1, 0, 0, 0, 0, 1];
      });
      triads["person:" + who] = { g: body, pick: body, label: lab };
    });
    api.persons = persons;
    setTimeout(() => at(0), 0);
  }

  window.addEventListener("resize", resize);
  update();
  resize();
  frameAll();
  render();
  api.ready = true;
})();
