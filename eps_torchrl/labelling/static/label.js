// Shows one pending pair at a time, animates both clips, and posts the answer.
(() => {
  const params = new URLSearchParams(location.search);
  const token = params.get("token") || "";
  const who = params.get("who") || localStorage.getItem("eps_labeller") || "";
  const keys = {ArrowLeft: "left", ArrowRight: "right", ArrowDown: "equal", ArrowUp: "cant_tell"};
  const background = new Image();
  background.src = "domain.png?token=" + encodeURIComponent(token);
  let pair = null, busy = false, frame = 0, timer = null, poller = null;

  const $ = (id) => document.getElementById(id);
  const api = (path, options = {}) => fetch(path, {
    ...options, headers: {"X-Label-Token": token, "Content-Type": "application/json"},
  }).then(async (r) => ({status: r.status, body: await r.json()}));

  function showProgress(p) {
    $("progress").textContent =
      `You have answered ${p.mine} · ${p.open} of ${p.pairs} pairs still need an answer`;
  }

  function drawPath(canvas, clip, t) {
    const ctx = canvas.getContext("2d"), w = canvas.width, h = canvas.height;
    const px = ([x, y]) => [x / clip.size * w, h - y / clip.size * h];
    ctx.clearRect(0, 0, w, h);
    if (background.complete && background.naturalWidth) ctx.drawImage(background, 0, 0, w, h);
    const pts = clip.points.slice(0, Math.min(t + 1, clip.points.length)).map(px);
    ctx.strokeStyle = "#d62728"; ctx.lineWidth = 3; ctx.beginPath();
    pts.forEach(([x, y], i) => (i ? ctx.lineTo(x, y) : ctx.moveTo(x, y)));
    ctx.stroke();
    const [x, y] = pts[pts.length - 1];
    ctx.fillStyle = "#d62728"; ctx.beginPath(); ctx.arc(x, y, 7, 0, 2 * Math.PI); ctx.fill();
  }

  const frames = {};
  function drawFrames(canvas, clip, t) {
    const ctx = canvas.getContext("2d");
    const key = canvas.id + ":" + (t % clip.frames.length);
    const img = frames[key] || (frames[key] = Object.assign(new Image(), {src: clip.frames[t % clip.frames.length]}));
    if (img.complete) ctx.drawImage(img, 0, 0, canvas.width, canvas.height);
    else img.onload = () => ctx.drawImage(img, 0, 0, canvas.width, canvas.height);
  }

  function draw() {
    if (!pair) return;
    const length = Math.max(...["left", "right"].map((s) =>
      (pair[s].points || pair[s].frames).length));
    const t = frame % (length + 4);  // hold the last frame briefly before repeating
    for (const side of ["left", "right"]) {
      const clip = pair[side];
      (clip.kind === "frames" ? drawFrames : drawPath)($(side), clip, Math.min(t, length - 1));
    }
    frame += 1;
  }

  function setBusy(value) {
    busy = value;
    document.querySelectorAll("button[data-choice]").forEach((b) => (b.disabled = value));
  }

  async function loadNext() {
    const {status, body} = await api("api/next?who=" + encodeURIComponent(who));
    if (status !== 200) { $("message").textContent = body.error; return; }
    showProgress(body.progress);
    pair = body.pair;
    clearInterval(timer);
    $("pair").hidden = !pair;
    $("done").hidden = !!pair;
    if (pair) {
      clearInterval(poller); poller = null;
      frame = 0; draw(); timer = setInterval(draw, 150);
      document.body.dataset.pairId = pair.id;
      setBusy(false);
    } else if (!poller) {
      delete document.body.dataset.pairId;
      poller = setInterval(loadNext, 3000);
    }
  }

  async function answer(choice) {
    if (!pair || busy) return;
    setBusy(true);
    const {status, body} = await api("api/answer", {
      method: "POST", body: JSON.stringify({pair_id: pair.id, who, choice}),
    });
    if (status === 200) { $("message").textContent = ""; }
    else { $("message").textContent = body.error; }
    await loadNext();
  }

  if (!who) { location.href = "instructions?token=" + encodeURIComponent(token); return; }
  document.querySelectorAll("button[data-choice]").forEach((b) =>
    b.addEventListener("click", () => answer(b.dataset.choice)));
  document.addEventListener("keydown", (e) => { if (keys[e.key]) { e.preventDefault(); answer(keys[e.key]); } });
  background.onload = draw;
  loadNext();
})();
