// mrr-fdi dashboard: one server-sent event stream (/api/stream) in, the operator's POSTs out.
// The server sends `config` once per connection, then an `update` four times a second with what changed:
// the supervisor's view, new events, and per module the new decimated residual points.
"use strict";

const LEVELS = ["OK", "WARN", "ERROR", "STALE"];
const EVENTS_SHOWN = 200;
const page = {
  config: null,
  health: null,
  sim: null,
  events: new Map(), // seq -> event
  plots: new Map(), // module -> plot
  connected: false, // the stream is live: the operator's buttons act only then
};

function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "text") node.textContent = v;
    else node.setAttribute(k, v);
  }
  for (const c of children) node.append(c);
  return node;
}

const levelName = (level) => LEVELS[level] ?? String(level);
const fmt = (x, digits = 3) => (x === null || x === undefined ? "-" : Number(x).toFixed(digits));

function describeDiagnosis(d) {
  if (!d) return "";
  const kind = d.kind === "free_swing" ? "free-swinging" : d.kind.replace("_", " ");
  let text = `${kind} since ${fmt(d.onset)} s, zeta about ${Number(d.zeta).toPrecision(3)} Nm`;
  text += `, ${Math.round(100 * d.explained)} % explained`;
  if (d.ended && d.end !== null) text += `; ended at about ${fmt(d.end)} s`;
  return text;
}

function agentText(v) {
  if (v.state === "removed") return "removed";
  if (v.present) return v.expected ? "present, expected" : "present";
  return v.expected ? "missing (expected)" : "gone";
}

// ------------------------------------------------------------------ modules
function renderHealth(h) {
  page.health = h;
  const overall = document.getElementById("overall");
  overall.textContent = levelName(h.level);
  overall.dataset.level = levelName(h.level);
  document.getElementById("overall-message").textContent = h.message;
  document.title = `${levelName(h.level)} - ${h.robot} - mrr-fdi`;

  const chain = document.getElementById("chain");
  chain.replaceChildren();
  h.modules.forEach((v, i) => {
    if (i > 0) chain.append(el("span", { class: "arrow", text: "→" }));
    chain.append(
      el(
        "div",
        { class: "link", "data-module": v.module, "data-level": levelName(v.level), "data-present": v.present },
        el("div", { class: "id", text: `module ${v.module}` }),
        el("div", { class: "st", text: `${levelName(v.level)} · ${v.state}` }),
      ),
    );
  });

  const tbody = document.querySelector("#modules tbody");
  const seen = new Set();
  for (const v of h.modules) {
    seen.add(String(v.module));
    let row = tbody.querySelector(`tr[data-module="${v.module}"]`);
    if (!row) {
      row = el("tr", { "data-module": v.module });
      for (const name of ["module", "level", "state", "agent", "detected", "diagnosis", "message", "actions"]) {
        row.append(el("td", { class: name }));
      }
      // rows stay in module order
      const after = [...tbody.children].find((r) => Number(r.dataset.module) > v.module);
      tbody.insertBefore(row, after ?? null);
    }
    row.dataset.level = levelName(v.level);
    row.dataset.state = v.state;
    row.dataset.present = v.present;
    row.dataset.latched = v.fault_latched;
    const cell = (name) => row.querySelector(`td.${name}`);
    cell("module").textContent = v.module;
    cell("level").replaceChildren(el("span", { class: "level", "data-level": levelName(v.level), text: levelName(v.level) }));
    cell("state").textContent = v.state;
    cell("agent").textContent = agentText(v);
    cell("detected").textContent = v.fault_latched ? fmt(v.detection_time) : "-";
    let diagnosis = describeDiagnosis(v.diagnosis);
    if (v.fault_latched) {
      const role = v.consequential_of ? `consequential of module ${v.consequential_of}` : "primary";
      diagnosis = diagnosis ? `${role}: ${diagnosis}` : `${role}; diagnosis pending`;
    }
    cell("diagnosis").textContent = diagnosis;
    cell("message").textContent = v.message;
    const actions = cell("actions");
    const wantReset = page.config?.role === "operator" && v.fault_latched && v.present;
    const button = actions.querySelector("button.reset");
    if (wantReset && !button) {
      const b = el("button", { class: "reset", type: "button", "data-module": v.module, text: "reset" });
      b.addEventListener("click", () => act("reset", { module: v.module }, `reset of module ${v.module}`));
      b.disabled = !page.connected;
      actions.append(b);
    } else if (!wantReset && button) {
      button.remove();
    }
    const plot = page.plots.get(v.module);
    if (plot) plot.setStatus(v);
  }
  for (const row of [...tbody.children]) if (!seen.has(row.dataset.module)) row.remove();
  renderOperator();
}

// ------------------------------------------------------------------ plots
class Plot {
  constructor(module) {
    this.module = module;
    this.t = [];
    this.e = [];
    this.thr = [];
    this.nthr = [];
    this.tauF = [];
    this.tauFHat = [];
    this.fault = [];
    this.root = el("div", { class: "plot", id: `plot-${module}`, "data-module": module, "data-points": 0 });
    this.status = el("span", { class: "st" });
    this.root.append(el("h3", {}, el("span", { text: `module ${module}` }), this.status));
    const eBox = el("div", { class: "chart e" });
    const tauBox = el("div", { class: "chart tau" });
    this.root.append(eBox, tauBox);
    const holder = document.getElementById("plots");
    const after = [...holder.children].find((p) => Number(p.dataset.module) > module);
    holder.insertBefore(this.root, after ?? null);
    const width = this.width();
    const axes = (y) => [
      { label: "sample time [s]", size: 34 },
      { label: y, size: 64, values: (u, ticks) => ticks.map((v) => Number(v).toPrecision(2)) },
    ];
    this.eChart = new uPlot(
      {
        width,
        height: 170,
        title: "e against ±threshold [Nm]",
        scales: { x: { time: false } },
        axes: axes("Nm"),
        series: [
          { label: "t [s]", value: (u, v) => fmt(v) },
          { label: "e", stroke: "#1565c0", width: 1.5 },
          { label: "+threshold", stroke: "#c62828", dash: [6, 4] },
          { label: "-threshold", stroke: "#c62828", dash: [6, 4] },
        ],
      },
      [[], [], [], []],
      eBox,
    );
    this.tauChart = new uPlot(
      {
        width,
        height: 170,
        title: "tau_f against tau_f_hat [Nm]",
        scales: { x: { time: false } },
        axes: axes("Nm"),
        series: [
          { label: "t [s]", value: (u, v) => fmt(v) },
          { label: "tau_f", stroke: "#2e7d32", width: 1.5 },
          { label: "tau_f_hat", stroke: "#6a1b9a", dash: [4, 3] },
        ],
      },
      [[], [], []],
      tauBox,
    );
  }

  width() {
    return Math.max(300, this.root.clientWidth - 12);
  }

  setStatus(v) {
    this.status.textContent = `${levelName(v.level)} · ${v.state}${v.present ? "" : " · no agent"}`;
  }

  series() {
    return [this.t, this.e, this.thr, this.nthr, this.tauF, this.tauFHat, this.fault];
  }

  clear() {
    for (const a of this.series()) a.length = 0;
  }

  add(points, window) {
    // points: [t, e, threshold, tau_f, tau_f_hat, fault], oldest first
    for (const [t, e, thr, tauF, tauFHat, fault] of points) {
      this.t.push(t);
      this.e.push(e);
      this.thr.push(thr);
      this.nthr.push(-thr);
      this.tauF.push(tauF);
      this.tauFHat.push(tauFHat);
      this.fault.push(fault);
    }
    const last = this.t.length ? this.t[this.t.length - 1] : 0;
    let drop = 0;
    while (drop < this.t.length && this.t[drop] < last - window) drop += 1;
    if (drop) for (const a of this.series()) a.splice(0, drop);
    this.dirty = true;
  }

  draw() {
    if (!this.dirty) return;
    this.dirty = false;
    this.eChart.setData([this.t, this.e, this.thr, this.nthr]);
    this.tauChart.setData([this.t, this.tauF, this.tauFHat]);
    this.root.dataset.points = this.t.length;
    this.root.dataset.lastT = this.t.length ? this.t[this.t.length - 1] : "";
    // a flag within the window shown (not since the page opened)
    this.root.dataset.flagging = this.fault.some(Boolean);
  }

  resize() {
    const width = this.width();
    this.eChart.setSize({ width, height: 170 });
    this.tauChart.setSize({ width, height: 170 });
  }
}

function renderTraces(traces) {
  const window = page.config?.window ?? 10;
  for (const [id, trace] of Object.entries(traces)) {
    const module = Number(id);
    let plot = page.plots.get(module);
    if (!plot) {
      plot = new Plot(module);
      page.plots.set(module, plot);
      const v = page.health?.modules.find((m) => m.module === module);
      if (v) plot.setStatus(v);
    }
    if (trace.reset) plot.clear();
    plot.add(trace.points, window);
  }
  for (const plot of page.plots.values()) plot.draw();
  renderClock();
}

// the header's sample time: the plots' right edge, drawn in the same update (the simulator's own time, polled
// once a second, only while no plot has points)
function renderClock() {
  let newest = null;
  for (const plot of page.plots.values()) {
    const n = plot.t.length;
    if (n && (newest === null || plot.t[n - 1] > newest)) newest = plot.t[n - 1];
  }
  const clock = document.getElementById("simtime");
  if (newest !== null) {
    clock.textContent = `t = ${fmt(newest, 2)} s`;
    clock.title = "sample time of the newest residual plotted";
  } else if (page.sim) {
    clock.textContent = `simulator t = ${fmt(page.sim.t, 1)} s`;
    clock.title = "the simulator's time (no residual plotted yet)";
  } else {
    clock.textContent = page.config?.role === "operator" ? "no simulator" : "";
    clock.title = "";
  }
}

// ------------------------------------------------------------------ events
function renderEvents(events) {
  for (const e of events) page.events.set(e.seq, e);
  const seqs = [...page.events.keys()].sort((a, b) => b - a);
  for (const s of seqs.slice(EVENTS_SHOWN)) page.events.delete(s);
  const tbody = document.querySelector("#events tbody");
  tbody.replaceChildren(
    ...seqs.slice(0, EVENTS_SHOWN).map((s) => {
      const e = page.events.get(s);
      // sample time, as the plots and the modules' table show it; the wall clock on hover
      const wall = new Date(e.stamp * 1000).toLocaleTimeString([], { hour12: false });
      const sampleTime = e.t === null || e.t === undefined ? "-" : fmt(e.t);
      return el(
        "tr",
        { "data-seq": e.seq, "data-kind": e.kind, "data-module": e.module },
        el("td", { text: e.seq }),
        el("td", { class: "t", text: sampleTime, title: `recorded at ${wall} (wall clock)` }),
        el("td", { text: e.kind }),
        el("td", { text: e.module }),
        el("td", { text: e.detail }),
      );
    }),
  );
}

// ------------------------------------------------------------------ the operator
function renderOperator() {
  if (page.config?.role !== "operator") return;
  const section = document.getElementById("operator");
  section.hidden = false;
  const sim = page.sim;
  const chain = sim ? sim.modules : [];
  const select = document.getElementById("inject-module");
  const current = select.value;
  const wanted = chain.map(String);
  if ([...select.options].map((o) => o.value).join() !== wanted.join()) {
    select.replaceChildren(...wanted.map((m) => el("option", { value: m, text: m })));
    if (wanted.includes(current)) select.value = current;
  }
  // nothing to act on without a simulator, nor while the services cannot be reached
  const off = !sim || !page.connected;
  document.getElementById("inject").disabled = off;
  document.getElementById("plug").disabled = off;
  const unplug = document.getElementById("unplug");
  unplug.disabled = off || chain.length < 2;
  unplug.textContent = chain.length ? `unplug module ${chain[chain.length - 1]} (the tip)` : "unplug the tip";
  for (const b of document.querySelectorAll("button.reset")) b.disabled = !page.connected;
  renderClock();
}

async function act(what, body, label) {
  const result = document.getElementById("action-result");
  result.dataset.ok = "";
  result.textContent = `${label}: asked`;
  try {
    const response = await fetch(`/api/${what}`, {
      method: "POST",
      credentials: "same-origin",
      headers: { "Content-Type": "application/json", "X-MRR-Request": "1" },
      body: JSON.stringify(body),
    });
    const answer = await response.json();
    result.dataset.ok = String(Boolean(answer.ok));
    result.textContent = answer.ok ? `${label}: done` : `${label}: ${answer.error}`;
  } catch (err) {
    result.dataset.ok = "false";
    result.textContent = `${label}: ${err}`;
  }
}

const SIZE_FIELD = { ramp: "rate", saturation: "level", bias: "size", gain_loss: "gain" };

function setUpOperator() {
  const kinds = document.getElementById("inject-kind");
  kinds.replaceChildren(...page.config.fault_kinds.map((k) => el("option", { value: k, text: k })));
  document.getElementById("inject-form").addEventListener("submit", (ev) => {
    ev.preventDefault();
    const module = Number(document.getElementById("inject-module").value);
    const kind = kinds.value;
    const body = { module, kind, in: Number(document.getElementById("inject-in").value || 0) };
    const size = document.getElementById("inject-size").value;
    if (size !== "" && SIZE_FIELD[kind]) body[SIZE_FIELD[kind]] = Number(size);
    act("inject", body, `${kind} on module ${module}`);
  });
  document.getElementById("plug").addEventListener("click", () => act("plug", {}, "plug"));
  document.getElementById("unplug").addEventListener("click", () => {
    const chain = page.sim ? page.sim.modules : [];
    if (chain.length) act("unplug", { module: chain[chain.length - 1] }, `unplug of module ${chain[chain.length - 1]}`);
  });
}

// ------------------------------------------------------------------ the stream
function applyConfig(config) {
  const first = page.config === null;
  page.config = config;
  document.getElementById("robot").textContent = config.robot;
  const role = document.getElementById("role");
  role.textContent = `as ${config.role}`;
  role.dataset.role = config.role;
  document.getElementById("window-note").textContent = `the last ${config.window} s of sample time, decimated`;
  if (first && config.role === "operator") setUpOperator();
}

function applyUpdate(u) {
  if (u.health) renderHealth(u.health);
  const error = document.getElementById("supervisor-error");
  error.hidden = !u.supervisor_error;
  error.textContent = u.supervisor_error ? `the supervisor does not answer (the view is its last): ${u.supervisor_error}` : "";
  if ("sim" in u) {
    page.sim = u.sim;
    renderOperator();
  }
  if (u.events_reset) page.events.clear(); // a restarted supervisor's history replaces the one held
  if (u.events || u.events_reset) renderEvents(u.events ?? []);
  if (u.traces) renderTraces(u.traces);
}

function setConnection(state, text) {
  const c = document.getElementById("connection");
  c.dataset.state = state;
  c.textContent = text;
  const connected = state === "live";
  if (connected !== page.connected) {
    page.connected = connected;
    renderOperator(); // the buttons follow the connection
  }
}

function connect() {
  const stream = new EventSource("/api/stream");
  stream.addEventListener("config", (ev) => applyConfig(JSON.parse(ev.data)));
  stream.addEventListener("update", (ev) => {
    setConnection("live", "live");
    applyUpdate(JSON.parse(ev.data));
  });
  // the browser reconnects by itself; the server then starts over with everything
  stream.onerror = () => setConnection("lost", "connection lost, retrying");
}

window.addEventListener("resize", () => {
  for (const plot of page.plots.values()) plot.resize();
});
connect();
