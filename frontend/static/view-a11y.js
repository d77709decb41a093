// Names for the 3D view's controls (the camera checkbox; the question is in the page). viser labels each control with a <label for>
// that points at the slider's wrapper, so the focusable thumb and the number box beside
// it have no accessible name; this copies the label onto both, as the page changes.
function nameControls() {
  for (const label of document.querySelectorAll("label[for]")) {
    const target = document.getElementById(label.htmlFor);
    if (!target) continue;
    const name = label.textContent.trim();
    const thumb = target.querySelector("[role=slider]");
    if (thumb && thumb.getAttribute("aria-label") !== name) thumb.setAttribute("aria-label", name);
    let row = target.parentElement;
    for (let depth = 0; row && depth < 4; depth += 1, row = row.parentElement) {
      const box = row.querySelector("input[inputmode=decimal], input[type=number]");
      if (box && !target.contains(box)) {
        if (box.getAttribute("aria-label") !== `${name}, value`) {
          box.setAttribute("aria-label", `${name}, value`);
        }
        break;
      }
    }
  }
}

let queued = false;
new MutationObserver(() => {
  if (queued) return;
  queued = true;
  requestAnimationFrame(() => {
    queued = false;
    nameControls();
  });
}).observe(document.documentElement, { childList: true, subtree: true });
