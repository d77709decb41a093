// Inside a participant's 3D view (viser's page under /s/<token>/view/): only what a
// participant needs. viser's settings ("Configuration & diagnostics") and commands
// buttons are hidden (its Share button is off on the server), and so is its "Software
// WebGL rendering detected" notice: the session page says it in one line of its own, and
// only when the frame rate is low. This script measures the frame rate and tells the
// page (postMessage, same origin), with whether the browser renders WebGL in software.
(() => {
  if (!location.pathname.startsWith("/s/")) return;  // a watcher's view keeps viser's
  const style = document.createElement("style");
  style.textContent = [
    "button:has(.tabler-icon-adjustments), button:has(.tabler-icon-arrow-back),",
    "button:has(.tabler-icon-list-search) { display: none !important; }",
    ".plba-hidden { display: none !important; }",
  ].join("\n");
  document.head.append(style);

  function hideSoftwareWarning() {
    for (const el of document.querySelectorAll("[class*=Notification-title]")) {
      if (el.textContent.includes("Software WebGL")) {
        const root = el.closest("[class*=Notification-root]") || el.parentElement;
        root.classList.add("plba-hidden");
      }
    }
  }
  new MutationObserver(hideSoftwareWarning)
    .observe(document.documentElement, { childList: true, subtree: true });

  function softwareRenderer() {
    try {
      const gl = document.createElement("canvas").getContext("webgl");
      const info = gl && gl.getExtension("WEBGL_debug_renderer_info");
      const renderer = info ? String(gl.getParameter(info.UNMASKED_RENDERER_WEBGL)) : "";
      return /swiftshader|llvmpipe|softpipe|software/i.test(renderer);
    } catch {
      return false;
    }
  }
  const software = softwareRenderer();
  let frames = 0;
  let since = performance.now();
  function frame(now) {
    frames += 1;
    if (now - since >= 2000) {
      const fps = (1000 * frames) / (now - since);
      window.plbaFps = fps;
      window.parent.postMessage({ plba: "view", fps, software }, location.origin);
      frames = 0;
      since = now;
    }
    requestAnimationFrame(frame);
  }
  requestAnimationFrame(frame);
})();
