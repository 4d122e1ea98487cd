// The report's behaviour: error counting, table sorting, the WebGL viewers, the test hooks.
(function () {
  'use strict';
  var body = document.body;
  var errors = 0;
  function fail(message) {
    errors += 1;
    body.dataset.errors = String(errors);
    var box = document.getElementById('errors');
    if (box) { box.hidden = false; box.textContent += message + '\n'; }
  }
  window.addEventListener('error', function (e) { fail(String(e.message)); });
  var consoleError = console.error;
  console.error = function () { fail(Array.prototype.join.call(arguments, ' ')); consoleError.apply(console, arguments); };

  // Sorting: a click on a header sorts by that column, again to reverse.
  function sortBy(th) {
    var table = th.closest('table');
    var tbody = table.tBodies[0];
    var column = Array.prototype.indexOf.call(th.parentNode.children, th);
    var ascending = th.getAttribute('aria-sort') !== 'ascending';
    var rows = Array.prototype.slice.call(tbody.rows);
    rows.sort(function (a, b) {
      var x = a.cells[column], y = b.cells[column];
      var vx = x.dataset.v, vy = y.dataset.v;
      var order;
      if (vx !== undefined && vy !== undefined) { order = parseFloat(vx) - parseFloat(vy); }
      else if (vx !== undefined) { order = -1; }
      else if (vy !== undefined) { order = 1; }
      else { order = x.textContent.localeCompare(y.textContent, undefined, { numeric: true }); }
      return ascending ? order : -order;
    });
    rows.forEach(function (r) { tbody.appendChild(r); });
    Array.prototype.forEach.call(th.parentNode.children, function (h) { h.setAttribute('aria-sort', 'none'); });
    th.setAttribute('aria-sort', ascending ? 'ascending' : 'descending');
  }
  Array.prototype.forEach.call(document.querySelectorAll('table.sortable th'), function (th) {
    th.addEventListener('click', function () { sortBy(th); });
  });

  function decode(text, Type) {
    var bin = atob(text);
    var bytes = new Uint8Array(bin.length);
    for (var i = 0; i < bin.length; i++) { bytes[i] = bin.charCodeAt(i); }
    return new Type(bytes.buffer);
  }

  var VERTEX = 'attribute vec3 p; attribute vec3 n; attribute vec3 c;' +
    'uniform mat3 r; uniform vec3 off; uniform float zoom; uniform float aspect; uniform float lit;' +
    'varying vec3 vc;' +
    'void main() { vec3 q = r * p + off; gl_Position = vec4(q.x * zoom / aspect, q.y * zoom, -q.z * 0.4, 1.0);' +
    ' gl_PointSize = 3.0; vec3 m = r * n; float d = dot(m, m);' +
    ' float light = d > 0.0 ? 0.35 + 0.65 * abs(m.z) * inversesqrt(d) : 1.0; vc = c * mix(1.0, light, lit); }';
  var FRAGMENT = 'precision mediump float; varying vec3 vc; void main() { gl_FragColor = vec4(vc, 1.0); }';

  function compile(gl, type, source) {
    var s = gl.createShader(type);
    gl.shaderSource(s, source);
    gl.compileShader(s);
    if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) { throw new Error('shader: ' + gl.getShaderInfoLog(s)); }
    return s;
  }

  // One shape's corner arrays: triangles expanded with flat normals, or points.
  function geometry(shape) {
    var p = decode(shape.p, Float32Array), c = decode(shape.c, Uint8Array);
    var f = shape.f ? decode(shape.f, Uint32Array) : new Uint32Array(0);
    var n = p.length / 3, lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
    for (var i = 0; i < n; i++) {
      for (var a = 0; a < 3; a++) { lo[a] = Math.min(lo[a], p[3 * i + a]); hi[a] = Math.max(hi[a], p[3 * i + a]); }
    }
    var centre = [0, 1, 2].map(function (a) { return (lo[a] + hi[a]) / 2; });
    var size = Math.max(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]) || 1;
    var width = hi[0] - lo[0];
    var corners = f.length ? f : null;
    var m = corners ? corners.length : n;
    var pos = new Float32Array(3 * m), nor = new Float32Array(3 * m), col = new Float32Array(3 * m);
    for (var k = 0; k < m; k++) {
      var v = corners ? corners[k] : k;
      for (var b = 0; b < 3; b++) { pos[3 * k + b] = p[3 * v + b] - centre[b]; col[3 * k + b] = c[3 * v + b] / 255; }
    }
    if (corners) {
      for (var t = 0; t < m; t += 3) {
        var e1 = [0, 1, 2].map(function (d) { return pos[3 * (t + 1) + d] - pos[3 * t + d]; });
        var e2 = [0, 1, 2].map(function (d) { return pos[3 * (t + 2) + d] - pos[3 * t + d]; });
        var cr = [e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]];
        var len = Math.hypot(cr[0], cr[1], cr[2]) || 1;
        for (var q = 0; q < 3; q++) { for (var d = 0; d < 3; d++) { nor[3 * (t + q) + d] = cr[d] / len; } }
      }
    }
    return { pos: pos, nor: nor, col: col, count: m, triangles: !!corners, size: size, width: width };
  }

  function viewer(canvas, shapes) {
    var gl = canvas.getContext('webgl', { antialias: true, preserveDrawingBuffer: true });
    var figure = canvas.parentNode.querySelector('figure.fallback');
    if (!gl) {
      canvas.hidden = true;
      if (figure) { figure.hidden = false; }
      canvas.dataset.drawn = 'none';
      return;
    }
    var program = gl.createProgram();
    gl.attachShader(program, compile(gl, gl.VERTEX_SHADER, VERTEX));
    gl.attachShader(program, compile(gl, gl.FRAGMENT_SHADER, FRAGMENT));
    gl.linkProgram(program);
    if (!gl.getProgramParameter(program, gl.LINK_STATUS)) { throw new Error('program: ' + gl.getProgramInfoLog(program)); }
    gl.useProgram(program);
    var where = {};
    ['r', 'off', 'zoom', 'aspect', 'lit'].forEach(function (u) { where[u] = gl.getUniformLocation(program, u); });
    var parts = shapes.map(geometry);
    var scale = 1 / Math.max.apply(null, parts.map(function (g) { return g.size; }));
    var step = 1.15 * scale * Math.max.apply(null, parts.map(function (g) { return Math.max(g.width, 0.5 * g.size); }));
    var buffers = parts.map(function (g) {
      function upload(data) { var b = gl.createBuffer(); gl.bindBuffer(gl.ARRAY_BUFFER, b); gl.bufferData(gl.ARRAY_BUFFER, data, gl.STATIC_DRAW); return b; }
      return { p: upload(g.pos.map(function (v) { return v * scale; })), n: upload(g.nor), c: upload(g.col) };
    });
    var yaw = 0, pitch = 0, zoom = 1.0;
    function draw() {
      var dpr = window.devicePixelRatio || 1;
      canvas.width = Math.max(1, Math.round(canvas.clientWidth * dpr));
      canvas.height = Math.max(1, Math.round(canvas.clientHeight * dpr));
      gl.viewport(0, 0, canvas.width, canvas.height);
      gl.clearColor(0.98, 0.98, 0.98, 1);
      gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
      gl.enable(gl.DEPTH_TEST);
      var cy = Math.cos(yaw), sy = Math.sin(yaw), cp = Math.cos(pitch), sp = Math.sin(pitch);
      // Column-major: R = Rx(pitch) · Ry(yaw).
      var r = [cy, sp * sy, -cp * sy, 0, cp, sp, sy, -sp * cy, cp * cy];
      gl.uniformMatrix3fv(where.r, false, r);
      var aspect = canvas.width / canvas.height;
      // The row of shapes fills the canvas: its width at most 1.9 × aspect, its height at most 1.8.
      var fit = Math.min(1.9 * aspect / (step * parts.length), 1.8);
      gl.uniform1f(where.zoom, zoom * fit);
      gl.uniform1f(where.aspect, aspect);
      parts.forEach(function (g, i) {
        var attrs = [['p', buffers[i].p], ['n', buffers[i].n], ['c', buffers[i].c]];
        attrs.forEach(function (a) {
          var loc = gl.getAttribLocation(program, a[0]);
          gl.bindBuffer(gl.ARRAY_BUFFER, a[1]);
          gl.enableVertexAttribArray(loc);
          gl.vertexAttribPointer(loc, 3, gl.FLOAT, false, 0, 0);
        });
        gl.uniform3f(where.off, (i - (parts.length - 1) / 2) * step, 0, 0);
        gl.uniform1f(where.lit, g.triangles ? 1 : 0);
        gl.drawArrays(g.triangles ? gl.TRIANGLES : gl.POINTS, 0, g.count);
      });
      canvas.dataset.drawn = 'webgl';
    }
    var drag = null;
    canvas.addEventListener('pointerdown', function (e) { drag = [e.clientX, e.clientY]; canvas.setPointerCapture(e.pointerId); });
    canvas.addEventListener('pointerup', function () { drag = null; });
    canvas.addEventListener('pointermove', function (e) {
      if (!drag) { return; }
      yaw += (e.clientX - drag[0]) * 0.01;
      pitch = Math.max(-1.5, Math.min(1.5, pitch + (e.clientY - drag[1]) * 0.01));
      drag = [e.clientX, e.clientY];
      draw();
    });
    canvas.addEventListener('wheel', function (e) { e.preventDefault(); zoom *= Math.exp(-e.deltaY * 0.001); draw(); }, { passive: false });
    canvas.addEventListener('dblclick', function () { yaw = 0; pitch = 0; zoom = 1; draw(); });
    window.addEventListener('resize', draw);
    draw();
  }

  var hash = {};
  location.hash.replace(/^#/, '').split('&').forEach(function (kv) {
    var i = kv.indexOf('=');
    if (i > 0) { hash[decodeURIComponent(kv.slice(0, i))] = decodeURIComponent(kv.slice(i + 1)); }
  });
  if (hash.view !== undefined) {
    var solo = document.getElementById('view-' + hash.view);
    if (solo) { body.classList.add('solo'); solo.classList.add('solo'); }
  }
  Array.prototype.forEach.call(document.querySelectorAll('canvas[data-view]'), function (canvas) {
    try {
      var data = JSON.parse(document.getElementById('view-data-' + canvas.dataset.view).textContent);
      viewer(canvas, data);
    } catch (e) {
      fail(String(e && e.message || e));
    }
  });
  if (hash.sort !== undefined) {
    var desc = /-desc$/.test(hash.sort);
    var key = hash.sort.replace(/-desc$/, '');
    var th = document.querySelector('table.sortable th[data-key="' + key + '"]');
    if (th) {
      th.dispatchEvent(new MouseEvent('click', { bubbles: true }));
      if (desc) { th.dispatchEvent(new MouseEvent('click', { bubbles: true })); }
    } else {
      fail('no column ' + key);
    }
  }
})();
