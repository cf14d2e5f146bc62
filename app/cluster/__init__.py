"""A classroom on one server and beyond: lab worker processes behind the front.

One Python process holds only about ten live lab tabs (viser and the simulations share one
GIL), so ``motionlab serve --workers N`` runs N lab worker processes (:mod:`.worker`, each a
:class:`app.lab.server.LabServer` with a small control endpoint) and the front places every
new tab on the least-loaded one (:mod:`.pool`). The browser sees one address: the front serves
viser's page and relays its websocket to the worker (:mod:`.relay`). A worker that dies is
started again; its tabs reconnect, through the relay, to a live worker in their last
configuration. Workers on other hosts can register with the front (:mod:`.remote`).
"""
