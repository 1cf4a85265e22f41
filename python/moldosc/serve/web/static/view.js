// The moldosc live view: draws the frames the server sends over its WebSocket (moldosc/serve/web/clients.py).
// Each trace arrives as the least and largest sample per pixel column; drawn as one vertical stroke per
// column, every peak of the samples stays visible. Frames are drawn at the display's pace
// (requestAnimationFrame): a frame that arrives between two paints replaces the one before.
"use strict";

(function () {
  const csrf = document.querySelector('meta[name="csrf"]').content;
  const role = document.querySelector('meta[name="role"]').content;
  const $ = (id) => document.getElementById(id);
  const COLORS = { piston: "#4aa3ff", mold: "#ffb347", reference: "#9aa5b1", intended: "#c77dff",
                   velocity: "#ffb347", casting: "#ff6b6b", strip: "rgba(255,107,107,0.16)" };

  // What the page measured, read by the browser tests (and useful in the console).
  const stats = { frames: 0, arrivals: [], paints: [], renderMs: [], longTasks: 0, lastFrame: null,
                  lastAnalysis: null, hello: null, results: [] };
  window.moldoscView = stats;
  stats.charts = null;
  if ("PerformanceObserver" in window) {
    try {
      new PerformanceObserver((list) => { stats.longTasks += list.getEntries().length; })
        .observe({ type: "longtask", buffered: true });
    } catch (e) { /* not in this browser */ }
  }
  const keep = (array, value, n) => { array.push(value); if (array.length > n) array.shift(); };

  let socket = null, hello = null, pending = null, analysisPending = null, requestId = 0;
  let windowS = 2;
  const charts = {};

  function size(el, height) { return { width: Math.max(200, el.clientWidth || 600), height: height }; }
  function columnsOf() { return Math.round(Math.min(4096, Math.max(16, $("positions").clientWidth || 600))); }

  // One stroke per column: x repeated, y alternating least and largest.
  function interleave(frame, trace, scale) {
    const n = frame.columns, width = (frame.end - frame.start) / n, t = trace || { low: [], high: [] };
    const x = new Array(2 * n), y = new Array(2 * n);
    for (let i = 0; i < n; i++) {
      const c = frame.start + (i + 0.5) * width;
      x[2 * i] = c; x[2 * i + 1] = c;
      const lo = t.low[i], hi = t.high[i];
      y[2 * i] = lo == null ? null : lo * scale; y[2 * i + 1] = hi == null ? null : hi * scale;
    }
    return [x, y];
  }

  function stripHook(u) {
    const frame = stats.lastFrame;
    if (!frame) return;
    const ctx = u.ctx;
    ctx.save();
    ctx.fillStyle = COLORS.strip;
    for (const [a, b] of frame.strips) {
      const x0 = u.valToPos(a, "x", true), x1 = u.valToPos(b, "x", true);
      ctx.fillRect(x0, u.bbox.top, Math.max(1, x1 - x0), u.bbox.height);
    }
    ctx.restore();
  }

  function filterHook(u) {
    const a = stats.lastAnalysis;
    if (!a) return;
    const ctx = u.ctx;
    ctx.save();
    ctx.strokeStyle = "#c77dff"; ctx.setLineDash([4, 4]); ctx.lineWidth = 1;
    for (const f of a.filters_hz) {
      const x = u.valToPos(f, "x", true);
      ctx.beginPath(); ctx.moveTo(x, u.bbox.top); ctx.lineTo(x, u.bbox.top + u.bbox.height); ctx.stroke();
    }
    ctx.restore();
  }

  function makeCharts() {
    const axes = (ylabel) => [{ stroke: "#8c99a6", grid: { stroke: "#26313c" } },
                              { stroke: "#8c99a6", grid: { stroke: "#26313c" }, label: ylabel, size: 60 }];
    const series = [{ label: "t [s]", value: (u, v) => v == null ? "" : v.toFixed(3) },
                    { label: "piston", stroke: COLORS.piston, width: 1 },
                    { label: "mold", stroke: COLORS.mold, width: 1 },
                    { label: "reference", stroke: COLORS.reference, width: 1, dash: [6, 4] }];
    if (hello.intended) series.push({ label: "intended mold (H(0)·r about its mean)", stroke: COLORS.intended, width: 1, dash: [2, 3] });
    charts.positions = new uPlot({ ...size($("positions"), 260), series, axes: axes("mm"),
      scales: { x: { time: false } }, cursor: { drag: { x: false, y: false } } },
      series.map(() => []), $("positions"));
    charts.velocity = new uPlot({ ...size($("velocity"), 220),
      series: [{ label: "t [s]", value: (u, v) => v == null ? "" : v.toFixed(3) },
               { label: "mold velocity", stroke: COLORS.velocity, width: 1 },
               { label: "−v_c (casting speed)", stroke: COLORS.casting, width: 1, dash: [6, 4] }],
      axes: axes("mm/s"), scales: { x: { time: false } }, hooks: { drawClear: [stripHook] },
      cursor: { drag: { x: false, y: false } } }, [[], [], []], $("velocity"));
    charts.spectra = new uPlot({ ...size($("spectra"), 220),
      series: [{ label: "f [Hz]", value: (u, v) => v == null ? "" : v.toFixed(2) },
               { label: "piston", stroke: COLORS.piston, width: 1 }, { label: "mold", stroke: COLORS.mold, width: 1 }],
      axes: [{ stroke: "#8c99a6", grid: { stroke: "#26313c" }, label: "Hz" },
             { stroke: "#8c99a6", grid: { stroke: "#26313c" }, size: 60, label: "m",
               values: (u, ticks) => ticks.map((v) => v == null ? "" : v.toExponential(0)) }],
      scales: { x: { time: false }, y: { distr: 3 } }, hooks: { draw: [filterHook] } }, [[], [], []], $("spectra"));
    charts.strip = new uPlot({ ...size($("strip"), 220),
      series: [{ label: "cycle" }, { label: "t_N", stroke: COLORS.casting, width: 0,
                                     points: { show: true, size: 7, fill: COLORS.casting } }],
      axes: [{ stroke: "#8c99a6", grid: { stroke: "#26313c" }, label: "cycle (0: latest)" },
             { stroke: "#8c99a6", grid: { stroke: "#26313c" }, label: "ms", size: 60 }],
      scales: { x: { time: false, range: (u, lo, hi) => [lo - 0.5, hi + 0.5] } } }, [[], []], $("strip"));
    stats.charts = charts;
    window.addEventListener("resize", () => {
      for (const [id, chart] of Object.entries(charts)) chart.setSize(size($(id), chart.height));
      sendView();
    });
  }

  function send(message) {
    if (socket && socket.readyState === WebSocket.OPEN) socket.send(JSON.stringify(message));
  }
  function sendView() { send({ type: "view", window_s: windowS, columns: columnsOf(), id: ++requestId }); }
  function acceptView(message) { if (message.ok && message.window_s != null) windowS = message.window_s; }
  function control(message) {
    $("control-message").textContent = "…";
    $("control-message").className = "message";
    send({ ...message, csrf, id: ++requestId });
  }

  function buildControls() {
    if (hello.mode !== "live") return;
    $("controls").hidden = false;
    const operator = hello.role === "operator";
    $("viewer-note").hidden = operator;
    for (const action of hello.actions) {
      const b = document.createElement("button");
      b.type = "button"; b.textContent = action[0].toUpperCase() + action.slice(1); b.disabled = !operator;
      b.dataset.action = action;
      b.addEventListener("click", () => control({ type: "action", name: action }));
      $("actions").appendChild(b);
    }
    for (const input of hello.inputs) {
      const row = document.createElement("div");
      row.className = "input";
      row.title = input.description;
      const label = document.createElement("span");
      label.textContent = `${input.name} [${input.unit}]`;
      const field = document.createElement("input");
      field.type = "number"; field.step = "any"; field.value = input.value; field.disabled = !operator;
      field.name = input.key;
      const set = document.createElement("button");
      set.type = "button"; set.textContent = "Set"; set.disabled = !operator; set.dataset.input = input.key;
      // A field that holds no number (empty, or text a number field cannot hold) is sent as its text: the
      // server refuses it with the reason; it is never read as 0.
      set.addEventListener("click", () => {
        const text = field.value.trim(), number = Number(text);
        control({ type: "control", name: input.key, value: text !== "" && Number.isFinite(number) ? number : text });
      });
      row.append(label, field, set);
      $("inputs").appendChild(row);
    }
  }

  function buildReplay() {
    if (hello.mode !== "replay") return;
    $("replay").hidden = false;
    const [start, end] = hello.span;
    const slider = $("slider");
    slider.min = start; slider.max = end; slider.step = (end - start) / 1000;
    // A drag moves the slider many times a frame: the position is sent at most every 100 ms (the last one wins).
    let seekTimer = null;
    slider.addEventListener("input", () => {
      if (seekTimer !== null) return;
      seekTimer = setTimeout(() => {
        seekTimer = null;
        send({ type: "seek", time: Number(slider.value), id: ++requestId });
      }, 100);
    });
    $("speed").addEventListener("change", () => send({ type: "speed", value: Number($("speed").value), id: ++requestId }));
    $("play").addEventListener("click", () => {
      const playing = $("play").textContent === "Pause";
      send({ type: playing ? "pause" : "play", id: ++requestId });
      $("play").textContent = playing ? "Play" : "Pause";
    });
  }

  const fmt = (v, digits) => v == null ? "–" : Number(v).toFixed(digits);
  function statusRows(s) {
    if (s.replay) {
      const r = s.replay, rows = [["file", hello.file], ["time", `${fmt(r.head_s, 3)} of ${fmt(r.end_s, 3)} s`],
                                  ["speed", `${r.speed} ×`], ["state", r.playing ? "playing" : "paused"]];
      if (hello.summary_t_n_s != null) rows.push(["simulate's t_N", `${fmt(hello.summary_t_n_s * 1e3, 3)} ms`]);
      const rec = s.recorded;
      if (rec) {
        rows.push(["steps", rec.steps], ["late steps", rec.late_steps],
                  ["lateness p99.9 / worst", `${fmt(rec.lateness_p999_s * 1e6, 0)} / ${fmt(rec.lateness_worst_s * 1e6, 0)} µs`],
                  ["watchdog trips", rec.watchdog_trips]);
      }
      return rows;
    }
    const p = s.packets || {};
    return [["state", s.error ? `STOPPED: ${s.error}` : (s.running ? "running" : "paused"), s.error],
            ["simulated time", `${fmt(s.sim_time_s, 3)} s`], ["steps", s.steps], ["late steps", s.late_steps, s.late_steps > 0],
            ["lateness p99.9 / worst", `${fmt(s.lateness_p999_s * 1e6, 0)} / ${fmt(s.lateness_worst_s * 1e6, 0)} µs`],
            ["watchdog", s.watchdog_tripped ? "TRIPPED" : "ok", s.watchdog_tripped], ["watchdog trips", s.watchdog_trips],
            ["packets in / applied", `${p.received} / ${p.applied}`], ["packets rejected", p.rejected, p.rejected > 0],
            ["packets out", p.sent], ["end stop", s.on_end_stop ? (s.on_end_stop > 0 ? "extended" : "retracted") : "–", s.on_end_stop],
            ["view: samples dropped", s.view_dropped_samples, s.view_dropped_samples > 0]]
      .concat(s.recording_error ? [["RECORDING", s.recording_error, true]] : []);
  }

  // Another door (OPC UA, another page) may change an input: shown unless its field is being edited.
  function showInputs(values) {
    for (const [key, value] of Object.entries(values || {})) {
      const field = document.querySelector(`#inputs input[name="${key}"]`);
      if (field && value != null && document.activeElement !== field && field.dataset.shown !== String(value)) {
        field.value = value; field.dataset.shown = String(value);
      }
    }
  }

  // The status is redrawn a few times a second, its cells changed in place (a page laid out anew at every
  // frame would spend the paint budget on layout).
  let statusAt = 0;
  function drawStatus(s) {
    const now = performance.now();
    if (now - statusAt < 250) return;
    statusAt = now;
    showInputs(s.inputs);
    const dl = $("status"), rows = statusRows(s);
    if (dl.children.length !== 2 * rows.length) {
      dl.replaceChildren(...rows.flatMap(() => [document.createElement("dt"), document.createElement("dd")]));
    }
    rows.forEach(([name, value, bad], i) => {
      const dt = dl.children[2 * i], dd = dl.children[2 * i + 1], text = value == null ? "–" : String(value);
      if (dt.textContent !== name) dt.textContent = name;
      if (dd.textContent !== text) dd.textContent = text;
      const cls = bad ? "bad" : "";
      if (dd.className !== cls) dd.className = cls;
    });
    if (s.replay && document.activeElement !== $("slider")) {
      $("slider").value = s.replay.head_s;
      $("head").textContent = `${fmt(s.replay.head_s, 2)} s`;
      $("play").textContent = s.replay.playing ? "Pause" : "Play";
    }
  }

  function drawAnalysis(a) {
    stats.lastAnalysis = a;
    const body = $("harmonics").tBodies[0];
    body.replaceChildren();
    if (!a) { charts.spectra.setData([[], [], []]); charts.strip.setData([[], []]); $("strip-summary").textContent = "waiting for 11 whole periods"; return; }
    charts.spectra.setData([a.spectrum.frequency_hz, a.spectrum.piston, a.spectrum.mold]);
    for (const h of a.harmonics) {
      const tr = document.createElement("tr");
      if (h.filter) tr.className = "filter";
      for (const text of [h.order, fmt(h.frequency_hz, 3), fmt(h.piston_m * 1e6, 2), fmt(h.mold_m * 1e6, 2), h.filter ? "●" : ""]) {
        const td = document.createElement("td"); td.textContent = text; tr.appendChild(td);
      }
      body.appendChild(tr);
    }
    const cycles = a.negative_strip.cycles, n = cycles.length;
    charts.strip.setData([cycles.map((_, i) => i - n + 1), cycles.map((v) => v * 1e3)]);
    $("strip-summary").textContent = `mean t_N ${fmt(a.negative_strip.mean_s * 1e3, 3)} ms over the last ${n} cycles at ${fmt(a.frequency_hz, 3)} Hz`;
  }

  function draw(frame) {
    const started = performance.now();
    stats.lastFrame = frame;
    const traces = frame.traces;
    const mm = frame.unit * 1e3;  // the traces come as whole multiples of frame.unit (m, m/s)
    const [x, piston] = interleave(frame, traces.piston, mm);
    const data = [x, piston, interleave(frame, traces.mold, mm)[1], interleave(frame, traces.reference, mm)[1]];
    if (hello.intended) data.push(interleave(frame, traces.intended, mm)[1]);
    charts.positions.setData(data);
    const [xv, v] = interleave(frame, traces.mold_velocity, mm);
    charts.velocity.setData([xv, v, xv.map(() => -hello.casting_speed * 1e3)]);
    if (frame.status) drawStatus(frame.status);
    keep(stats.renderMs, performance.now() - started, 2000);
  }

  function paint(now) {
    keep(stats.paints, now, 4000);
    if (pending) {
      if (analysisPending !== undefined) { drawAnalysis(analysisPending); analysisPending = undefined; }
      draw(pending);
      pending = null;
    }
    requestAnimationFrame(paint);
  }

  function onResult(message) {
    keep(stats.results, message, 100);
    if (message.request === "view") {
      $("view-message").textContent = message.ok ? "" : message.reason;
      acceptView(message);
      if (!message.ok) $("window").value = windowS;  // the field shows the window drawn
    } else if (message.request === "control" || message.request === "action") {
      const el = $("control-message");
      el.textContent = message.ok ? "applied" : message.reason;
      el.className = message.ok ? "message ok" : "message";
      // The fields show the plant's values again at the next status (a refused value is not the plant's).
      if (!message.ok) for (const field of document.querySelectorAll("#inputs input")) field.dataset.shown = "";
    }
  }

  function connect() {
    const scheme = location.protocol === "https:" ? "wss" : "ws";
    socket = new WebSocket(`${scheme}://${location.host}/ws`);
    socket.addEventListener("open", () => { $("connection").textContent = "connected"; $("connection").className = "badge ok"; });
    socket.addEventListener("close", (event) => {
      $("connection").textContent = `disconnected${event.reason ? ": " + event.reason : ""}`;
      $("connection").className = "badge bad";
      if (event.code === 4401) { location.href = "/login"; return; }
      setTimeout(connect, 2000);
    });
    socket.addEventListener("message", (event) => {
      const message = JSON.parse(event.data);
      if (message.type === "hello") {
        const first = hello === null;
        hello = message; stats.hello = message;
        document.title = `moldosc — ${message.plant}`;
        $("title").textContent = `moldosc — ${message.plant} (${message.mode === "live" ? "live" : "replay of " + message.file})`;
        if (first) { makeCharts(); buildControls(); buildReplay(); requestAnimationFrame(paint); }
        sendView();
        if (!first && message.mode === "replay") {
          // A new connection is a new replay: it continues where this page was, at its speed.
          send({ type: "seek", time: Number($("slider").value), id: ++requestId });
          send({ type: "speed", value: Number($("speed").value), id: ++requestId });
          if ($("play").textContent === "Play") send({ type: "pause", id: ++requestId });
        }
      } else if (message.type === "frame") {
        stats.frames++;
        keep(stats.arrivals, performance.now(), 2000);
        if ("analysis" in message) analysisPending = message.analysis;
        pending = message;
      } else if (message.type === "result") {
        onResult(message);
      }
    });
  }

  // The server checks the window (and says why it refuses one); the page keeps the last one it accepted.
  $("window").addEventListener("change", () => {
    const previous = windowS;
    windowS = Number($("window").value);
    sendView();
    windowS = previous;
  });
  analysisPending = undefined;
  connect();
})();
