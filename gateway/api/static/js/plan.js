// The room plan on a canvas, to scale, redrawn on every animation frame from the page's state.
const COLOURS = { fresh: "#3a3", late: "#e90", missing: "#d22" };
const TRAIL_S = 3; // the live trail fades out over this many seconds

export class Plan {
  constructor(canvas, state) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.state = state;
    this.view = { x0: 0, x1: 10, y0: 0, y1: 8 };
    this.scale = 1;
    this.ox = 0;
    this.oy = 0;
  }

  setBounds(b) { this.view = b; }

  // metres <-> CSS pixels inside the canvas (y up in the room, down on screen)
  toPixel(x, y) { return [this.ox + (x - this.view.x0) * this.scale, this.oy - (y - this.view.y0) * this.scale]; }
  toRoom(px, py) { return [this.view.x0 + (px - this.ox) / this.scale, this.view.y0 + (this.oy - py) / this.scale]; }

  fit() {
    const dpr = window.devicePixelRatio || 1;
    const w = this.canvas.clientWidth, h = this.canvas.clientHeight;
    if (this.canvas.width !== Math.round(w * dpr) || this.canvas.height !== Math.round(h * dpr)) {
      this.canvas.width = Math.round(w * dpr);
      this.canvas.height = Math.round(h * dpr);
    }
    this.ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    const pad = 24, v = this.view;
    this.scale = Math.min((w - 2 * pad) / (v.x1 - v.x0), (h - 2 * pad) / (v.y1 - v.y0));
    this.ox = (w - this.scale * (v.x1 - v.x0)) / 2;
    this.oy = h - (h - this.scale * (v.y1 - v.y0)) / 2;
    return [w, h];
  }

  path(polygon, close = true) {
    const c = this.ctx;
    c.beginPath();
    polygon.forEach(([x, y], i) => { const [px, py] = this.toPixel(x, y); if (i) c.lineTo(px, py); else c.moveTo(px, py); });
    if (close) c.closePath();
  }

  draw(now) {
    const c = this.ctx, s = this.state;
    const [w, h] = this.fit();
    c.clearRect(0, 0, w, h);
    const mesh = s.mesh;
    if (!mesh) return;
    this.grid();
    if (mesh.walk_zone) {
      this.path(mesh.walk_zone);
      c.fillStyle = "#e8f0e0"; c.fill();
      c.setLineDash([6, 4]); c.strokeStyle = "#9a8"; c.lineWidth = 1; c.stroke(); c.setLineDash([]);
    }
    for (const area of mesh.presence_ignore_areas || []) {  // a door's sweep: not counted as presence
      this.path(area);
      c.fillStyle = "rgba(150, 150, 150, 0.25)"; c.fill();
      c.setLineDash([2, 3]); c.strokeStyle = "#888"; c.lineWidth = 1; c.stroke(); c.setLineDash([]);
    }
    if (mesh.room) { this.path(mesh.room); c.strokeStyle = "#333"; c.lineWidth = 4; c.stroke(); }
    if (s.history.active && s.history.heat && s.history.grid) this.heat(s.history.grid);
    this.zones(s);
    this.links(s);
    this.nodes(s);
    this.spots(s);
    if (s.history.active) this.historyTrail(s.history); else this.liveTrail(s, now);
    this.overlay(s, w);
  }

  grid() {
    const c = this.ctx, v = this.view;
    c.strokeStyle = "#eee"; c.lineWidth = 1; c.fillStyle = "#aaa"; c.font = "10px system-ui";
    for (let x = Math.ceil(v.x0); x <= v.x1; x++) {
      const [px, py0] = this.toPixel(x, v.y0), [, py1] = this.toPixel(x, v.y1);
      c.beginPath(); c.moveTo(px, py0); c.lineTo(px, py1); c.stroke();
      c.fillText(`${x}`, px + 2, py0 - 2);
    }
    for (let y = Math.ceil(v.y0); y <= v.y1; y++) {
      const [px0, py] = this.toPixel(v.x0, y), [px1] = this.toPixel(v.x1, y);
      c.beginPath(); c.moveTo(px0, py); c.lineTo(px1, py); c.stroke();
      c.fillText(`${y}`, px0 + 2, py - 2);
    }
  }

  heat(g) {
    const c = this.ctx;
    for (let j = 0; j < g.ny; j++) {
      for (let i = 0; i < g.nx; i++) {
        const v = g.cells[j * g.nx + i];
        if (!v) continue;
        const a = Math.sqrt(v / g.max);
        const [px, py] = this.toPixel(g.x0 + i * g.cellM, g.y0 + (j + 1) * g.cellM);
        c.fillStyle = `rgba(220, ${Math.round(120 * (1 - a))}, 0, ${0.15 + 0.6 * a})`;
        c.fillRect(px, py, g.cellM * this.scale + 0.5, g.cellM * this.scale + 0.5);
      }
    }
  }

  zones(s) {
    const c = this.ctx;
    for (const z of s.zones) {
      const occupied = s.occupied.has(z.id);
      this.path(z.polygon);
      c.fillStyle = occupied ? "rgba(255, 170, 40, 0.45)" : "rgba(90, 120, 200, 0.12)"; c.fill();
      c.strokeStyle = z.id === s.selectedZone ? "#05c" : occupied ? "#c70" : "#57a"; c.lineWidth = z.id === s.selectedZone ? 3 : 1.5;
      c.stroke();
      const [px, py] = this.toPixel(...z.polygon[0]);
      c.fillStyle = "#235"; c.font = "12px system-ui"; c.fillText(z.name, px + 4, py - 4);
    }
    if (s.draft) {
      const pts = s.draft.points;
      if (pts.length) {
        this.path(pts, false);
        c.strokeStyle = "#05c"; c.lineWidth = 2; c.setLineDash([4, 3]); c.stroke(); c.setLineDash([]);
        for (const [x, y] of pts) { const [px, py] = this.toPixel(x, y); c.fillStyle = "#05c"; c.fillRect(px - 3, py - 3, 6, 6); }
      }
    }
  }

  links(s) {
    const c = this.ctx, byId = s.nodesById;
    for (const link of s.mesh.links) {
      const [a, b] = link.split("-").map(Number);
      if (!byId[a] || !byId[b]) continue;
      const [x1, y1] = this.toPixel(byId[a].x, byId[a].y), [x2, y2] = this.toPixel(byId[b].x, byId[b].y);
      const st = s.linkStates[link];
      c.strokeStyle = st ? COLOURS[st] : "#ccd";
      c.lineWidth = st === "missing" ? 2.5 : 1.5;
      c.beginPath(); c.moveTo(x1, y1); c.lineTo(x2, y2); c.stroke();
    }
  }

  nodes(s) {
    const c = this.ctx;
    for (const n of s.mesh.nodes) {
      const [px, py] = this.toPixel(n.x, n.y);
      const lost = s.nodeConnected[n.id] === false;
      c.beginPath(); c.arc(px, py, 10, 0, 2 * Math.PI);
      c.fillStyle = lost ? "#bbb" : n.role === "receiver" ? "#4a8" : "#246"; c.fill();
      c.fillStyle = "#fff"; c.font = "bold 11px system-ui"; c.textAlign = "center"; c.textBaseline = "middle";
      c.fillText(`${n.id}`, px, py);
      c.textAlign = "start"; c.textBaseline = "alphabetic";
    }
  }

  spots(s) {
    const c = this.ctx, cal = s.calibration;
    cal.spots.forEach((spot, i) => {
      const [px, py] = this.toPixel(spot.x, spot.y);
      c.beginPath(); c.arc(px, py, i === cal.current ? 12 : 7, 0, 2 * Math.PI);
      c.strokeStyle = spot.point ? "#070" : i === cal.current ? "#05c" : "#888"; c.lineWidth = 2; c.stroke();
      c.fillStyle = "#333"; c.font = "11px system-ui"; c.fillText(`${i + 1}`, px + 12, py - 8);
    });
  }

  marker(x, y, alpha) {
    const c = this.ctx, [px, py] = this.toPixel(x, y);
    c.beginPath(); c.arc(px, py, 8, 0, 2 * Math.PI);
    c.fillStyle = `rgba(210, 40, 40, ${alpha})`; c.fill();
    c.strokeStyle = "#fff"; c.lineWidth = 2; c.stroke();
  }

  liveTrail(s, now) {
    const c = this.ctx, trail = s.trail;
    const tLast = trail.length ? trail[trail.length - 1].tLocal : now;
    for (let i = 1; i < trail.length; i++) {
      const a = trail[i - 1], b = trail[i];
      const age = (tLast - b.tLocal) / 1000;
      if (age > TRAIL_S) continue;
      const [x1, y1] = this.toPixel(a.x, a.y), [x2, y2] = this.toPixel(b.x, b.y);
      c.strokeStyle = `rgba(210, 40, 40, ${0.6 * (1 - age / TRAIL_S)})`; c.lineWidth = 3;
      c.beginPath(); c.moveTo(x1, y1); c.lineTo(x2, y2); c.stroke();
    }
    const m = s.marker;
    if (m && m.x !== null) this.marker(m.x, m.y, s.stale ? 0.3 : 0.4 + 0.6 * (m.quality ?? 1));
  }

  historyTrail(hist) {
    const c = this.ctx, shown = hist.shown;
    c.strokeStyle = "rgba(40, 80, 200, 0.7)"; c.lineWidth = 2;
    let drawing = false;
    c.beginPath();
    for (const p of shown) {
      if (p.x === null) { drawing = false; continue; }
      const [px, py] = this.toPixel(p.x, p.y);
      if (drawing) c.lineTo(px, py); else c.moveTo(px, py);
      drawing = true;
    }
    c.stroke();
    const m = hist.marker;
    if (m && m.x !== null) this.marker(m.x, m.y, 1);
  }

  overlay(s, w) {
    const c = this.ctx;
    let text = null;
    if (!s.connected) text = "gateway unreachable: reconnecting";
    else if (s.history.active) text = null;
    else if (s.stale) text = `stale: no position for ${s.staleForS.toFixed(1)} s`;
    else if (s.marker && s.marker.present === false) text = "nobody in the room";
    else if (s.marker && s.marker.people >= 2) text = "two or more people: no single position";
    if (!text) return;
    c.font = "bold 18px system-ui";
    const tw = c.measureText(text).width;
    c.fillStyle = "rgba(255, 255, 255, 0.85)"; c.fillRect(w / 2 - tw / 2 - 12, 8, tw + 24, 30);
    c.fillStyle = s.connected && !s.stale ? "#555" : "#b00"; c.fillText(text, w / 2 - tw / 2, 29);
  }
}
