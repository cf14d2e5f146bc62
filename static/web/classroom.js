// motionlab classroom pages: a heartbeat while a signed-in student has a page open, so the
// instructor's dashboard can list who is connected now. No dependencies, same origin only.
(function () {
  "use strict";
  var url = document.body && document.body.getAttribute("data-heartbeat");
  if (!url) return;
  function beat() {
    if (document.visibilityState === "hidden") return;
    fetch(url, {method: "POST", credentials: "same-origin"}).catch(function () {});
  }
  beat();
  setInterval(beat, 30000);
  document.addEventListener("visibilitychange", beat);
})();
