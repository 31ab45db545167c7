/* insbench site: sort a table by a clicked header, filter the leaderboard rows by the select
   boxes. The filters live in the address's hash (index.html#family=land&role=learned), so a
   filtered view can be linked; a hash without "=" is an ordinary anchor and is left alone.
   No library, no network. */
(function () {
  "use strict";

  var form = document.getElementById("filters");

  function sortValue(row, index) {
    var cell = row.cells[index];
    var value = cell.getAttribute("data-sort");
    return value === null ? cell.textContent.trim() : value;
  }

  // Numbers numerically, text alphabetically; blanks last in either direction.
  function compare(a, b, direction) {
    if (a === "" || b === "") {
      return (a === "") - (b === "");
    }
    var x = Number(a), y = Number(b);
    var order = isNaN(x) || isNaN(y) ? a.localeCompare(b) : x - y;
    return direction * order;
  }

  function sortBy(table, th) {
    var index = th.cellIndex;
    var direction = th.getAttribute("aria-sort") === "ascending" ? -1 : 1;
    var headers = table.tHead.rows[0].cells;
    for (var i = 0; i < headers.length; i++) {
      headers[i].removeAttribute("aria-sort");
    }
    th.setAttribute("aria-sort", direction === 1 ? "ascending" : "descending");
    var body = table.tBodies[0];
    var rows = Array.prototype.slice.call(body.rows);
    // Array.prototype.sort is stable: ties keep the order of the previous sort.
    rows.sort(function (r, s) {
      return compare(sortValue(r, index), sortValue(s, index), direction);
    });
    rows.forEach(function (row) { body.appendChild(row); });
  }

  function chosen() {
    var out = {};
    if (!form) {
      return out;
    }
    Array.prototype.forEach.call(form.elements, function (el) {
      if (el.tagName === "SELECT" && el.value !== "") {
        out[el.name] = el.value;
      }
    });
    return out;
  }

  function matches(row, filters) {
    return Object.keys(filters).every(function (name) {
      return row.getAttribute("data-" + name) === filters[name];
    });
  }

  // The hash's "name=value&..." and back; "+" stays a plus (unmodelled terms join with it).
  function parse(hash) {
    var out = {};
    hash.split("&").forEach(function (pair) {
      var at = pair.indexOf("=");
      if (at > 0) {
        out[decodeURIComponent(pair.slice(0, at))] = decodeURIComponent(pair.slice(at + 1));
      }
    });
    return out;
  }

  function format(filters) {
    return Object.keys(filters).map(function (name) {
      return encodeURIComponent(name) + "=" + encodeURIComponent(filters[name]);
    }).join("&");
  }

  // Write the filters into the address; an anchor (no "=") is kept while nothing is filtered.
  function keepInAddress(filters) {
    var hash = format(filters), current = location.hash.slice(1);
    if (hash === current || (!hash && current.indexOf("=") === -1)) {
      return;
    }
    history.replaceState(null, "", location.pathname + location.search + (hash ? "#" + hash : ""));
  }

  function apply() {
    var filters = chosen();
    Array.prototype.forEach.call(document.querySelectorAll("table.leaderboard"), function (t) {
      var rows = t.tBodies[0].rows, shown = 0;
      for (var i = 0; i < rows.length; i++) {
        rows[i].hidden = !matches(rows[i], filters);
        shown += rows[i].hidden ? 0 : 1;
      }
      var count = t.querySelector("caption .count");
      if (count) {
        count.textContent = "(" + shown + " of " + rows.length + " rows shown)";
      }
    });
    if (form) {
      keepInAddress(filters);
    }
  }

  // Set the select boxes from the hash and filter; false when the hash holds no filter.
  function fromHash() {
    var hash = location.hash.slice(1);
    if (!form || hash.indexOf("=") === -1) {
      return false;
    }
    var wanted = parse(hash);
    Array.prototype.forEach.call(form.elements, function (el) {
      if (el.tagName === "SELECT") {
        el.value = wanted[el.name] || "";
      }
    });
    apply();
    return true;
  }

  Array.prototype.forEach.call(document.querySelectorAll("table"), function (table) {
    Array.prototype.forEach.call(table.querySelectorAll("th.sortable"), function (th) {
      th.tabIndex = 0;
      th.addEventListener("click", function () { sortBy(table, th); });
      th.addEventListener("keydown", function (e) {
        if (e.key === "Enter" || e.key === " ") {
          e.preventDefault();
          sortBy(table, th);
        }
      });
    });
  });
  if (form) {
    form.addEventListener("change", apply);
    // "show all": the form resets its selects after this event, so filter after it.
    form.addEventListener("reset", function () { setTimeout(apply, 0); });
    window.addEventListener("hashchange", fromHash);
  }
  if (!fromHash()) {
    apply();
  }
})();
