// Tables rendered from data. A column says what its header reads and how its cell shows
// an item: `text(item)` for plain text, or `render(item)` returning the cell's content
// with `key(item)` saying when that content changes, and optionally `update(td, item)`
// for what may change in place (a button's disabled state). A refresh rebuilds only the
// cells whose text or key changed, so an open <details>, a focused button or a
// selection in a cell survive it, and rows are matched to items by `id(item)`, never by
// position.

export function renderHead(table, columns) {
  const row = document.createElement("tr");
  for (const column of columns) {
    const th = document.createElement("th");
    th.scope = "col";
    th.textContent = column.head;
    if (column.className) th.className = column.className;
    row.append(th);
  }
  table.tHead.replaceChildren(row);
}

function fill(td, column, item) {
  const key = String(column.key ? column.key(item) : column.text(item));
  if (td.dataset.key !== key) {
    td.dataset.key = key;
    if (column.render) td.replaceChildren(column.render(item));
    else td.textContent = key;
  }
  if (column.update) column.update(td, item);
}

// Makes the rows of `table`'s body show `items` in order; each row keeps its latest
// item as `row.item`.
export function renderRows(table, columns, items, id) {
  const body = table.tBodies[0];
  const wanted = new Set(items.map((item) => String(id(item))));
  const old = new Map();
  for (const row of [...body.rows]) {
    if (wanted.has(row.dataset.id)) old.set(row.dataset.id, row);
    else row.remove();
  }
  // Rows already in order are not moved (moving a row would take the focus out of it).
  items.forEach((item, index) => {
    const key = String(id(item));
    let row = old.get(key);
    if (!row) {
      row = document.createElement("tr");
      row.dataset.id = key;
      for (const column of columns) {
        const td = document.createElement("td");
        if (column.className) td.className = column.className;
        row.append(td);
      }
    }
    row.item = item;
    columns.forEach((column, i) => fill(row.cells[i], column, item));
    if (body.rows[index] !== row) body.insertBefore(row, body.rows[index] || null);
  });
}
