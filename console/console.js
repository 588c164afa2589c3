// The SALM console: opens an episode's watch stream (GET /v1/episodes/{id}/watch) and draws every
// step as an SVG top-down view; sends what the person types to POST /v1/episodes/{id}/feedback and
// shows what it was understood as; replays a finished episode from its memory pages. It speaks
// only the documented API. What was last drawn is kept on `window.salmConsole.drawn` (read back
// from the SVG elements themselves), so a test can check the picture, not the data behind it.
"use strict";

(() => {
  const $ = (id) => document.getElementById(id);
  const SVG = "http://www.w3.org/2000/svg";
  const FIELDS = ["task", "goal", "user_id", "social_distance_m", "max_speed", "norm", "follow_distance_m"];
  // Metres the scene keeps around everything it has shown.
  const MARGIN_M = 1.0;
  // Seconds of motion a velocity arrow shows.
  const ARROW_S = 1.0;
  // Robot positions the trail keeps, and the jump (metres) that starts a new trail (a new scene).
  const TRAIL_POINTS = 400;
  const TRAIL_BREAK_M = 1.5;
  const SPARK_POINTS = 120;
  const RL_RGB = [31, 119, 180];
  const LM_RGB = [255, 127, 14];

  const state = {
    id: null,
    token: null,
    ws: null,
    live: false,
    episode: null,
    guidance: null,
    followBand: 0.5,
    trail: [],
    bounds: null,
    latencies: [],
    skipped: 0,
    pending: null,
    frames: 0,
    replay: null,
    reconnect: null,
  };

  const api = (window.salmConsole = {
    drawn: null,
    firstDrawMs: null,
    events: 0,
    open,
    replay: startReplay,
  });

  function status(text) {
    $("status").textContent = text;
  }

  function el(tag, attrs = {}, text) {
    const e = document.createElementNS(SVG, tag);
    for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
    if (text !== undefined) e.textContent = text;
    return e;
  }

  function fmt(v, digits = 2) {
    return Number(v).toFixed(digits);
  }

  async function call(method, path, body) {
    const headers = { Authorization: `Bearer ${state.token}` };
    if (body !== undefined) headers["Content-Type"] = "application/json";
    const resp = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
    const data = await resp.json().catch(() => ({}));
    if (!resp.ok) {
      const message = data.error ? `${data.error.code}: ${data.error.message}` : `HTTP ${resp.status}`;
      const err = new Error(message);
      err.status = resp.status;
      throw err;
    }
    return data;
  }

  // ---- opening an episode -------------------------------------------------------------------

  function readForm() {
    state.id = $("episode-id").value.trim();
    state.token = $("episode-token").value.trim();
    return state.id && state.token;
  }

  function reset() {
    stopReplay();
    if (state.ws) {
      state.ws.onclose = null;
      state.ws.close();
      state.ws = null;
    }
    clearTimeout(state.reconnect);
    state.trail = [];
    state.bounds = null;
    state.latencies = [];
    state.skipped = 0;
    state.guidance = null;
    $("timeline").replaceChildren();
    $("chat-log").replaceChildren();
  }

  function open(id, token) {
    if (id) $("episode-id").value = id;
    if (token) $("episode-token").value = token;
    if (!readForm()) {
      status("Give an episode id and a token.");
      return;
    }
    reset();
    history.replaceState(null, "", `#id=${encodeURIComponent(state.id)}&token=${encodeURIComponent(state.token)}`);
    connect();
  }

  function connect() {
    const scheme = location.protocol === "https:" ? "wss" : "ws";
    const url = `${scheme}://${location.host}/v1/episodes/${encodeURIComponent(state.id)}/watch?token=${encodeURIComponent(state.token)}`;
    status(`Connecting to episode ${state.id}…`);
    const ws = new WebSocket(url);
    state.ws = ws;
    ws.onmessage = (msg) => onFrame(JSON.parse(msg.data));
    ws.onclose = (ev) => {
      state.ws = null;
      state.live = false;
      if (ev.code === 4000) {
        status(`Episode ${state.id} has ended. Replaying it from memory.`);
        startReplay();
      } else if (ev.code === 1006 && !state.episode) {
        // Refused before the upgrade (ended, unknown, wrong token): the REST view says why.
        explainRefusal();
      } else {
        status(`Connection closed (${ev.code}${ev.reason ? `: ${ev.reason}` : ""}); reconnecting…`);
        state.reconnect = setTimeout(connect, 1000);
      }
    };
  }

  async function explainRefusal() {
    try {
      const view = await call("GET", `/v1/episodes/${encodeURIComponent(state.id)}`);
      if (view.status === "ended") {
        status(`Episode ${state.id} has ended. Replaying it from memory.`);
        startReplay();
      } else {
        status(`Could not watch episode ${state.id}; retrying…`);
        state.reconnect = setTimeout(connect, 2000);
      }
    } catch (e) {
      status(`Could not open episode ${state.id}: ${e.message}`);
    }
  }

  async function listEpisodes() {
    state.token = $("episode-token").value.trim();
    const list = $("episode-list");
    try {
      const data = await call("GET", "/v1/episodes");
      list.replaceChildren();
      for (const ep of data.episodes) {
        const li = document.createElement("li");
        const b = document.createElement("button");
        b.type = "button";
        b.textContent = `${ep.id} — ${ep.status}, ${ep.task}, ${ep.method}, ${new Date(ep.created_at_ms).toLocaleString()}`;
        b.addEventListener("click", () => open(ep.id, state.token));
        li.append(b);
        list.append(li);
      }
      status(`${data.episodes.length} episodes.`);
    } catch (e) {
      status(`Listing needs the admin token (${e.message}).`);
    }
  }

  // ---- the watch stream ------------------------------------------------------------------------

  function onFrame(f) {
    api.events += 1;
    switch (f.type) {
      case "hello":
        state.live = true;
        state.episode = f.episode;
        state.followBand = f.follow_band_half_width_m;
        setGuidance(f.episode.guidance, []);
        $("scene-mode").textContent = `live · ${f.episode.method} · ${f.episode.task}`;
        status(`Watching episode ${f.episode.id} (${f.episode.method}, ${f.episode.task}).`);
        loadTimeline(f.episode).catch(() => {});
        break;
      case "step":
        schedule({ observation: f.observation, command: f.command });
        break;
      case "guidance":
        setGuidance(f.guidance, f.changed);
        addTimeline("version", `v${f.guidance.version}: ${describeChange(f.guidance, f.changed)}`);
        break;
      case "feedback":
        addTimeline("feedback", `“${f.text}” (${f.channel}) → ${f.understood}`);
        break;
      case "skipped":
        state.skipped += f.skipped;
        $("cmd-skipped").textContent = String(state.skipped);
        break;
      case "error":
        status(`The server refused a frame: ${f.message}`);
        break;
    }
  }

  // Draws at most once per animation frame, always the newest step.
  function schedule(step) {
    const first = state.pending === null;
    state.pending = step;
    if (first) requestAnimationFrame(() => {
      const s = state.pending;
      state.pending = null;
      draw(s.observation, s.command, state.guidance);
    });
  }

  // ---- guidance, timeline, chat ---------------------------------------------------------------

  function showValue(field, g) {
    const v = g[field];
    if (v === null || v === undefined) return "none";
    if (field === "goal") return `(${fmt(v.x)}, ${fmt(v.y)})`;
    if (field.endsWith("_m")) return `${fmt(v)} m`;
    if (field === "max_speed") return `${fmt(v)} m/s`;
    return String(v);
  }

  function setGuidance(g, changed) {
    if (state.guidance && g.version < state.guidance.version) return;
    state.guidance = g;
    const version = $("guidance-version");
    version.textContent = `version ${g.version}`;
    version.dataset.version = String(g.version);
    for (const field of FIELDS) {
      const cell = $(`g-${field}`);
      cell.textContent = showValue(field, g);
      cell.dataset.value = JSON.stringify(g[field]);
      cell.parentElement.classList.toggle("changed", changed.includes(field));
    }
    if (api.drawn) redrawRing();
  }

  function describeChange(g, changed) {
    if (!changed.length) return "no change";
    return changed.map((f) => `${f} = ${showValue(f, g)}`).join(", ");
  }

  function addTimeline(kind, text) {
    const li = document.createElement("li");
    li.className = kind;
    li.textContent = text;
    const list = $("timeline");
    list.append(li);
    list.scrollTop = list.scrollHeight;
  }

  // The timeline needs the versions and the feedback, not the steps: the page asks for the steps
  // after the episode's last command (the `hello` view's), so it holds at most the few decided
  // since. Without a last command (a new episode, or one just revived) it starts from the first
  // step, one page at most.
  async function loadTimeline(episode) {
    const last = episode.last_command ? `&after=${episode.last_command.seq}` : "";
    const page = await call("GET", `/v1/episodes/${encodeURIComponent(state.id)}/memory?limit=1000${last}`);
    fillTimeline(page);
  }

  function fillTimeline(page) {
    const items = [];
    for (const v of page.guidance_versions) {
      const g = v.guidance;
      const what = v.feedback_id === null ? "opening guidance" : `after feedback #${v.feedback_id}`;
      const text = `v${g.version} (${what}): social distance ${fmt(g.social_distance_m)} m, max speed ${fmt(g.max_speed)} m/s, ${g.norm}`;
      items.push({ at: v.created_at_ms, kind: "version", text });
    }
    for (const f of page.feedback) {
      items.push({ at: f.received_at_ms, kind: "feedback", text: `“${f.text}” (${f.channel}) → ${f.understood}` });
    }
    items.sort((a, b) => a.at - b.at);
    $("timeline").replaceChildren();
    for (const i of items) addTimeline(i.kind, `${new Date(i.at).toLocaleTimeString()} ${i.text}`);
  }

  function say(kind, content) {
    const li = document.createElement("li");
    li.className = kind;
    li.append(...content);
    const log = $("chat-log");
    log.append(li);
    log.scrollTop = log.scrollHeight;
    return li;
  }

  async function sendFeedback(text) {
    say("you", [`You: ${text}`]);
    try {
      const reply = await call("POST", `/v1/episodes/${encodeURIComponent(state.id)}/feedback`, { text });
      const parts = [`Robot: ${reply.understood}`];
      for (const c of reply.clamped) {
        const m = document.createElement("mark");
        m.className = "clamped";
        m.textContent = ` ${c.field} clamped: asked ${c.requested}, applied ${c.applied}`;
        parts.push(m);
      }
      const li = say("robot", parts);
      li.dataset.understood = reply.understood;
      li.dataset.version = String(reply.guidance.version);
      setGuidance(reply.guidance, reply.changed);
    } catch (e) {
      say("refused", [`Not sent: ${e.message}`]);
    }
  }

  // ---- drawing --------------------------------------------------------------------------------

  function grow(bounds, x, y, r = 0) {
    if (!bounds) return { x0: x - r, x1: x + r, y0: y - r, y1: y + r };
    return {
      x0: Math.min(bounds.x0, x - r),
      x1: Math.max(bounds.x1, x + r),
      y0: Math.min(bounds.y0, y - r),
      y1: Math.max(bounds.y1, y + r),
    };
  }

  function fitView(obs, g) {
    let b = state.bounds;
    b = grow(b, obs.robot.px, obs.robot.py, obs.robot.radius + g.social_distance_m);
    for (const h of obs.humans) b = grow(b, h.px, h.py, h.radius);
    if (g.goal) b = grow(b, g.goal.x, g.goal.y, 0.3);
    if (
      !state.bounds ||
      b.x0 < state.bounds.x0 || b.x1 > state.bounds.x1 || b.y0 < state.bounds.y0 || b.y1 > state.bounds.y1
    ) {
      state.bounds = b;
      const x = Math.floor(b.x0 - MARGIN_M);
      const y = Math.floor(-b.y1 - MARGIN_M);
      const w = Math.ceil(b.x1 + MARGIN_M) - x;
      const h = Math.ceil(-b.y0 + MARGIN_M) - y;
      $("scene").setAttribute("viewBox", `${x} ${y} ${w} ${h}`);
      drawGrid(x, y, w, h);
    }
  }

  function drawGrid(x, y, w, h) {
    const grid = $("grid");
    grid.replaceChildren();
    for (let gx = x; gx <= x + w; gx += 1) {
      grid.append(el("line", { x1: gx, y1: y, x2: gx, y2: y + h, class: gx === 0 ? "axis" : "" }));
    }
    for (let gy = y; gy <= y + h; gy += 1) {
      grid.append(el("line", { x1: x, y1: gy, x2: x + w, y2: gy, class: gy === 0 ? "axis" : "" }));
    }
  }

  // Which block drove the command: the fusion weights of RL and LM when there are any.
  function driver(sources) {
    if (sources && sources.weights) {
      const [rl, lm] = sources.weights;
      const share = rl + lm > 0 ? lm / (rl + lm) : 0;
      const rgb = RL_RGB.map((c, i) => Math.round(c + (LM_RGB[i] - c) * share));
      const name = share > 0.66 ? "language model" : share < 0.34 ? "RL policy" : "RL and language model";
      // How old the language answer in use is: a slow model shows here before it shows anywhere else.
      const age = Number.isFinite(sources.lm_age_s) ? `; language answer ${fmt(sources.lm_age_s)} s old` : "";
      return { colour: `rgb(${rgb.join(",")})`, name: `${name} (RL ${fmt(rl)}, LM ${fmt(lm)}${age})`, key: share > 0.5 ? "lm" : "rl" };
    }
    if (sources && sources.rl) return { colour: `rgb(${RL_RGB.join(",")})`, name: "RL policy", key: "rl" };
    return { colour: "#7f7f7f", name: "the method alone (no blocks)", key: "none" };
  }

  function ringRadius(obs, g) {
    return obs.robot.radius + g.social_distance_m;
  }

  function redrawRing() {
    const last = state.lastDrawn;
    if (last) draw(last.obs, last.cmd, state.guidance);
  }

  function draw(obs, cmd, g) {
    if (!g) return;
    state.lastDrawn = { obs, cmd };
    fitView(obs, g);
    const rx = obs.robot.px;
    const ry = -obs.robot.py;

    // Trail: a jump means a new scene.
    const prev = state.trail[state.trail.length - 1];
    if (prev && Math.hypot(prev[0] - rx, prev[1] - ry) > TRAIL_BREAK_M) state.trail = [];
    if (!prev || prev[0] !== rx || prev[1] !== ry) state.trail.push([rx, ry]);
    if (state.trail.length > TRAIL_POINTS) state.trail.shift();
    $("trail").setAttribute("points", state.trail.map((p) => `${fmt(p[0], 3)},${fmt(p[1], 3)}`).join(" "));

    // Goal.
    const goal = $("goal-mark");
    if (g.goal) {
      goal.setAttribute("visibility", "visible");
      $("goal").setAttribute("cx", g.goal.x);
      $("goal").setAttribute("cy", -g.goal.y);
      const s = 0.18;
      $("goal-cross").setAttribute(
        "d",
        `M${g.goal.x - s},${-g.goal.y - s} L${g.goal.x + s},${-g.goal.y + s} M${g.goal.x - s},${-g.goal.y + s} L${g.goal.x + s},${-g.goal.y - s}`,
      );
    } else {
      goal.setAttribute("visibility", "hidden");
    }

    // People.
    const userId = obs.user_id ?? g.user_id;
    const humans = $("humans");
    humans.replaceChildren();
    let gap = Infinity;
    let user = null;
    for (const h of obs.humans) {
      const isUser = userId !== null && userId !== undefined && h.id === userId;
      const d = Math.hypot(h.px - obs.robot.px, h.py - obs.robot.py) - h.radius - obs.robot.radius;
      if (isUser) user = h;
      else gap = Math.min(gap, d);
      const c = el("circle", {
        cx: h.px, cy: -h.py, r: h.radius,
        class: `human${isUser ? " user" : ""}${!isUser && d < g.social_distance_m ? " close" : ""}`,
        "data-id": h.id,
      });
      c.append(el("title", {}, isUser ? `the user (id ${h.id})` : `pedestrian ${h.id}`));
      humans.append(c);
      humans.append(el("line", {
        x1: h.px, y1: -h.py, x2: h.px + h.vx * ARROW_S, y2: -(h.py + h.vy * ARROW_S),
        class: "velocity", "marker-end": "url(#arrow)",
      }));
      if (isUser) humans.append(el("text", { x: h.px + h.radius + 0.05, y: -h.py - h.radius, class: "label" }, "user"));
    }

    // The follow band around the user (HF).
    const band = $("follow-band");
    if (g.task === "hf" && user) {
      band.setAttribute("visibility", "visible");
      band.setAttribute("cx", user.px);
      band.setAttribute("cy", -user.py);
      band.setAttribute("r", g.follow_distance_m);
      band.setAttribute("stroke-width", 2 * state.followBand);
    } else {
      band.setAttribute("visibility", "hidden");
    }

    // The robot, its social-distance ring and its command.
    const ring = $("ring");
    ring.setAttribute("visibility", "visible");
    ring.setAttribute("cx", rx);
    ring.setAttribute("cy", ry);
    ring.setAttribute("r", fmt(ringRadius(obs, g), 4));
    const who = driver(cmd.sources);
    const robot = $("robot");
    robot.setAttribute("visibility", "visible");
    robot.setAttribute("cx", rx);
    robot.setAttribute("cy", ry);
    robot.setAttribute("r", obs.robot.radius);
    robot.setAttribute("fill", who.colour);
    robot.classList.toggle("safety", cmd.safety !== "none");
    const v = $("robot-velocity");
    v.setAttribute("x1", rx);
    v.setAttribute("y1", ry);
    v.setAttribute("x2", rx + cmd.vx * ARROW_S);
    v.setAttribute("y2", ry - cmd.vy * ARROW_S);
    const label = $("safety-label");
    if (cmd.safety !== "none") {
      label.setAttribute("visibility", "visible");
      label.setAttribute("x", rx + obs.robot.radius + 0.1);
      label.setAttribute("y", ry + obs.robot.radius + 0.3);
      label.textContent = cmd.safety.replace(/_/g, " ");
    } else {
      label.setAttribute("visibility", "hidden");
    }

    // The command panel, the latency sparkline, the text alternative.
    $("cmd-seq").textContent = `${cmd.seq} (t ${fmt(cmd.t)} s, guidance v${cmd.guidance_version})`;
    $("cmd-v").textContent = `(${fmt(cmd.vx)}, ${fmt(cmd.vy)}) m/s`;
    $("cmd-driver").textContent = who.name;
    $("cmd-safety").textContent = cmd.safety;
    $("cmd-gap").textContent = Number.isFinite(gap) ? `${fmt(gap)} m` : "none";
    if (!state.replay) pushLatency(cmd.latency_us);
    $("scene-desc").textContent =
      `Robot at (${fmt(obs.robot.px)}, ${fmt(obs.robot.py)}) moving at (${fmt(cmd.vx)}, ${fmt(cmd.vy)}) m/s, ` +
      `${obs.humans.length} people, closest pedestrian ${Number.isFinite(gap) ? fmt(gap) + " m" : "none"}, ` +
      `social distance ${fmt(g.social_distance_m)} m.`;

    state.frames += 1;
    const scene = $("scene");
    scene.dataset.frame = String(state.frames);
    scene.dataset.seq = String(cmd.seq);
    api.drawn = {
      frame: state.frames,
      seq: cmd.seq,
      t: cmd.t,
      robot: { x: parseFloat(robot.getAttribute("cx")), y: -parseFloat(robot.getAttribute("cy")), r: parseFloat(robot.getAttribute("r")) },
      ring_r: parseFloat(ring.getAttribute("r")),
      humans: humans.querySelectorAll("circle").length,
      user_marked: humans.querySelectorAll("circle.user").length,
      goal_drawn: goal.getAttribute("visibility") === "visible",
      follow_band_drawn: band.getAttribute("visibility") === "visible",
      trail_points: state.trail.length,
      driver: who.key,
      robot_fill: robot.getAttribute("fill"),
      safety: cmd.safety,
      guidance_version: g.version,
      replay: Boolean(state.replay),
    };
    if (api.firstDrawMs === null) api.firstDrawMs = performance.now();
  }

  function pushLatency(us) {
    state.latencies.push(us);
    if (state.latencies.length > SPARK_POINTS) state.latencies.shift();
    const max = Math.max(...state.latencies, 1);
    const pts = state.latencies.map((l, i) => `${i},${fmt(30 - (l / max) * 28, 2)}`).join(" ");
    $("spark").setAttribute("points", pts);
    const sorted = [...state.latencies].sort((a, b) => a - b);
    const p50 = sorted[Math.floor(sorted.length / 2)];
    $("latency-text").textContent =
      `Server latency of the last ${sorted.length} commands: median ${p50} µs, highest ${sorted[sorted.length - 1]} µs, latest ${us} µs.`;
  }

  // ---- replay ---------------------------------------------------------------------------------

  async function fetchMemory() {
    const steps = [];
    let versions = [];
    let feedback = [];
    let after = null;
    for (;;) {
      const q = after === null ? "" : `&after=${after}`;
      const page = await call("GET", `/v1/episodes/${encodeURIComponent(state.id)}/memory?limit=1000${q}`);
      steps.push(...page.steps);
      if (after === null) {
        versions = page.guidance_versions;
        feedback = page.feedback;
      }
      if (page.next_after === null || page.next_after === undefined) break;
      after = page.next_after;
    }
    return { steps, versions, feedback };
  }

  async function startReplay() {
    if (!readForm()) {
      status("Give an episode id and a token.");
      return;
    }
    if (state.ws) {
      state.ws.onclose = null;
      state.ws.close();
      state.ws = null;
    }
    clearTimeout(state.reconnect);
    stopReplay();
    status(`Loading the memory of episode ${state.id}…`);
    let memory;
    try {
      memory = await fetchMemory();
    } catch (e) {
      status(`Could not read episode ${state.id}: ${e.message}`);
      return;
    }
    if (!memory.steps.length) {
      status(`Episode ${state.id} has no steps to replay.`);
      return;
    }
    fillTimeline({ guidance_versions: memory.versions, feedback: memory.feedback });
    state.trail = [];
    state.bounds = null;
    const byVersion = new Map(memory.versions.map((v) => [v.guidance.version, v.guidance]));
    state.replay = { ...memory, byVersion, at: 0, timer: null, playing: true };
    const pos = $("replay-pos");
    pos.max = String(memory.steps.length - 1);
    pos.value = "0";
    $("replay-controls").hidden = false;
    $("replay-play").textContent = "Pause";
    $("scene-mode").textContent = "replay";
    status(`Replaying episode ${state.id}: ${memory.steps.length} steps.`);
    replayStep();
  }

  function showReplayStep(i) {
    const r = state.replay;
    const s = r.steps[i];
    const g = r.byVersion.get(s.guidance_version) || state.guidance;
    if (!g) return;
    state.guidance = null;
    setGuidance(g, []);
    const cmd = { seq: s.seq, t: s.t, vx: s.vx, vy: s.vy, guidance_version: s.guidance_version, sources: s.sources, safety: s.safety, latency_us: s.latency_us };
    draw(s.observation, cmd, g);
    $("replay-pos").value = String(i);
    $("replay-at").textContent = `step ${i + 1} of ${r.steps.length}, t ${fmt(s.t)} s`;
  }

  function replayStep() {
    const r = state.replay;
    if (!r) return;
    showReplayStep(r.at);
    if (!r.playing || r.at >= r.steps.length - 1) {
      if (r.at >= r.steps.length - 1) {
        r.playing = false;
        $("replay-play").textContent = "Play";
      }
      return;
    }
    const dt = Math.min(Math.max(r.steps[r.at + 1].t - r.steps[r.at].t, 0.02), 1.0);
    r.at += 1;
    r.timer = setTimeout(replayStep, dt * 1000);
  }

  function stopReplay() {
    if (state.replay) clearTimeout(state.replay.timer);
    state.replay = null;
    $("replay-controls").hidden = true;
  }

  // ---- wiring ---------------------------------------------------------------------------------

  $("open-form").addEventListener("submit", (e) => {
    e.preventDefault();
    open();
  });
  $("replay-button").addEventListener("click", () => startReplay());
  $("list-button").addEventListener("click", () => listEpisodes());
  $("chat-form").addEventListener("submit", (e) => {
    e.preventDefault();
    const input = $("chat-input");
    const text = input.value.trim();
    if (!text) return;
    if (!state.id) {
      status("Open an episode first.");
      return;
    }
    input.value = "";
    sendFeedback(text);
  });
  $("replay-play").addEventListener("click", () => {
    const r = state.replay;
    if (!r) return;
    clearTimeout(r.timer);
    if (r.playing) {
      r.playing = false;
      $("replay-play").textContent = "Play";
    } else {
      if (r.at >= r.steps.length - 1) r.at = 0;
      r.playing = true;
      $("replay-play").textContent = "Pause";
      replayStep();
    }
  });
  $("replay-pos").addEventListener("input", (e) => {
    const r = state.replay;
    if (!r) return;
    clearTimeout(r.timer);
    r.playing = false;
    $("replay-play").textContent = "Play";
    r.at = Number(e.target.value);
    showReplayStep(r.at);
  });
  $("live-button").addEventListener("click", () => open());

  const params = new URLSearchParams(location.hash.slice(1));
  if (params.get("id") && params.get("token")) open(params.get("id"), params.get("token"));
})();
