// phasebench site: sortable tables and a check that every image loaded. No dependencies, no
// network. Sorting: click a header (again to reverse), or open a page with
// #sort=<table>:<column index>:<asc|desc> (e.g. index.html#sort=counting-v2:5:desc).
"use strict";

function cellValue(row, col, type) {
  const cell = row.cells[col];
  const raw = cell.dataset.value !== undefined ? cell.dataset.value : cell.textContent.trim();
  if (type === "num") {
    const v = parseFloat(raw);
    return Number.isNaN(v) ? -Infinity : v;
  }
  return raw.toLowerCase();
}

function sortTable(table, col, dir) {
  const th = table.tHead.rows[0].cells[col];
  const type = th.dataset.type || "text";
  const body = table.tBodies[0];
  const rows = Array.from(body.rows);
  const sign = dir === "desc" ? -1 : 1;
  rows.sort((a, b) => {
    const x = cellValue(a, col, type), y = cellValue(b, col, type);
    return x < y ? -sign : x > y ? sign : 0;
  });
  rows.forEach((r) => body.appendChild(r));
  Array.from(table.tHead.rows[0].cells).forEach((c) => c.classList.remove("sorted-asc", "sorted-desc"));
  th.classList.add(dir === "desc" ? "sorted-desc" : "sorted-asc");
  table.dataset.sorted = col + ":" + dir;
}

function initSorting() {
  document.querySelectorAll("table.sortable").forEach((table) => {
    Array.from(table.tHead.rows[0].cells).forEach((th, col) => {
      th.addEventListener("click", () => {
        const dir = th.classList.contains("sorted-asc") ? "desc" : "asc";
        sortTable(table, col, dir);
      });
    });
  });
  const m = /sort=([^:&]+):(\d+):(asc|desc)/.exec(decodeURIComponent(location.hash));
  if (m) {
    const table = document.querySelector('table[data-table="' + m[1] + '"]');
    if (table) sortTable(table, parseInt(m[2], 10), m[3]);
  }
}

function checkImages() {
  const broken = Array.from(document.images).filter((img) => !img.complete || img.naturalWidth === 0);
  broken.forEach((img) => img.classList.add("broken"));
  document.body.dataset.images = document.images.length + " loaded " + (document.images.length - broken.length);
  if (broken.length > 0) {
    const warn = document.createElement("p");
    warn.id = "site-warning";
    warn.textContent = "Missing images: " + broken.map((i) => i.getAttribute("src")).join(", ");
    document.querySelector("main").prepend(warn);
  }
}

initSorting();
window.addEventListener("load", checkImages);
