// switchpush dashboard: the live parts of the server-rendered pages. A
// running task's page follows its event stream and refreshes the
// server-rendered fragment an event changes; the cells page places each
// cell's object and pusher from the cells stream. No library, no build.
(function () {
  "use strict";
  // For tests and the curious: each DOM update made from an event, with
  // the event's server time and the moment the DOM changed (Unix ms).
  window.__sse = [];

  // Refreshes a section from its data-src; one fetch at a time per
  // section, the last request winning.
  function refresher(el) {
    var busy = false, again = null;
    function run(info) {
      if (busy) { again = info; return; }
      busy = true;
      fetch(el.dataset.src, { credentials: "same-origin", headers: { "Accept": "text/html" } })
        .then(function (r) { if (!r.ok) throw new Error(el.dataset.src + ": HTTP " + r.status); return r.text(); })
        .then(function (html) {
          el.innerHTML = html;
          if (info) {
            el.dataset.seq = String(info.seq);
            window.__sse.push({ part: el.id, seq: info.seq, kind: info.kind, event_ms: info.unix_ms, dom_ms: Date.now() });
          }
        })
        .catch(function (e) { console.warn(String(e)); })
        .then(function () { busy = false; if (again) { var next = again; again = null; run(next); } });
    }
    return run;
  }

  function followTask(root) {
    if (root.dataset.final === "true" || !window.EventSource) return;
    var parts = {};
    ["summary", "curves", "episodes", "details"].forEach(function (id) {
      var el = document.getElementById(id);
      if (el) parts[id] = refresher(el);
    });
    function refresh(names, info) { names.forEach(function (n) { if (parts[n]) parts[n](info); }); }
    var es = new EventSource(root.dataset.events);
    function on(kind, handler) {
      es.addEventListener(kind, function (e) {
        var ev; try { ev = JSON.parse(e.data); } catch (x) { return; }
        handler({ seq: ev.seq, unix_ms: ev.unix_ms, kind: kind, event: ev });
      });
    }
    on("state", function (info) {
      var state = info.event.state || "";
      var final = /SUCCEEDED|FAILED|CANCELLED/.test(state);
      if (final) {
        es.close();
        root.dataset.final = "true";
        var cancel = document.getElementById("cancel-form");
        if (cancel) cancel.remove();
        refresh(["summary", "curves", "episodes", "details"], info);
      } else {
        refresh(["summary"], info);
      }
    });
    on("epoch", function (info) { refresh(["curves"], info); });
    on("episode", function (info) { refresh(["episodes"], info); });
    es.addEventListener("error", function (e) {
      if (!e.data) return; // a dropped connection: the browser reconnects
      es.close();
      var why = e.data;
      try { why = JSON.parse(e.data).error.message; } catch (x) { /* as sent */ }
      var note = document.createElement("p");
      note.className = "notice error";
      note.id = "stream-ended";
      note.textContent = "Live updates stopped: " + why + ". Reload the page to follow the task again.";
      root.insertBefore(note, root.firstChild.nextSibling);
    });
  }

  // The badge class of a cell status (as the server renders it).
  var CELL_CLASS = { READY: "state-succeeded", MOVING: "state-running", HALTED: "state-cancelled", FAULT: "state-failed" };

  function followCells(root) {
    if (!window.EventSource) return;
    var reload = refresher(root);
    window.__cellFrames = 0;
    var es = new EventSource(root.dataset.liveCells);
    es.addEventListener("cells", function (e) {
      var snap; try { snap = JSON.parse(e.data); } catch (x) { return; }
      // The cards are redrawn when the set of cells, or what a cell says
      // of itself (its description), changes.
      var ids = snap.cells.map(function (c) { return c.cell_id + (c.described ? "+" : ""); }).sort().join(",");
      var shown = Array.prototype.map.call(root.querySelectorAll("article.cell"), function (a) { return a.dataset.cell + (a.dataset.described === "true" ? "+" : ""); }).sort().join(",");
      // ... but not while an operator is typing in one of its forms.
      var typing = Array.prototype.some.call(root.querySelectorAll("input"), function (i) {
        return i.type !== "hidden" && (i.value !== "" || i === document.activeElement);
      });
      if (ids !== shown && !typing) { reload(null); return; }
      snap.cells.forEach(function (c) {
        var g = root.querySelector('g.live[data-cell="' + c.cell_id + '"]');
        if (!g) return;
        var ox = +g.dataset.ox, oy = +g.dataset.oy, s = +g.dataset.scale;
        var obj = g.querySelector(".live-object"), pusher = g.querySelector(".live-pusher");
        if (c.object) {
          var deg = -c.object[2] * 180 / Math.PI;
          obj.setAttribute("transform", "translate(" + (ox + c.object[0] * s).toFixed(1) + " " + (oy - c.object[1] * s).toFixed(1) + ") rotate(" + deg.toFixed(1) + ")");
        }
        if (c.pusher) {
          pusher.setAttribute("cx", (ox + c.pusher[0] * s).toFixed(1));
          pusher.setAttribute("cy", (oy - c.pusher[1] * s).toFixed(1));
          pusher.style.opacity = c.lifted ? "0.4" : "1";
        }
        var badge = root.querySelector('[data-cell-status="' + c.cell_id + '"]');
        if (badge && badge.textContent !== c.status) {
          badge.textContent = c.status;
          badge.className = "badge " + (CELL_CLASS[c.status] || "state-queued");
        }
        var text = function (attr, value) {
          var el = root.querySelector("[" + attr + '="' + c.cell_id + '"]');
          if (el && el.textContent !== value) el.textContent = value;
        };
        text("data-cell-reason", c.reason);
        text("data-cell-claim", c.claimed_by || "nobody");
        if (c.halt_note) {
          text("data-halt-note", c.halt_note);
          var note = root.querySelector('[data-halt-note="' + c.cell_id + '"]');
          if (note) note.hidden = false;
        }
      });
      window.__cellFrames += 1;
    });
  }

  // Loads a chosen JSON file into the textarea the input names.
  function fileLoader(input) {
    input.addEventListener("change", function () {
      var f = input.files && input.files[0];
      var target = document.getElementById(input.dataset.fills);
      if (!f || !target) return;
      f.text().then(function (t) { target.value = t; });
    });
  }

  document.addEventListener("DOMContentLoaded", function () {
    var task = document.querySelector("[data-live-task]");
    if (task) followTask(task);
    var cells = document.querySelector("[data-live-cells]");
    if (cells) followCells(cells);
    Array.prototype.forEach.call(document.querySelectorAll("input[type=file][data-fills]"), fileLoader);
  });
})();
