"""The live web view of a running testbed, and the same view over a recording (docs/web-view.md).

:class:`~moldosc.serve.web.server.WebServer` serves one page (``static/view.js``, charts by the vendored
uPlot) over HTTP on loopback or HTTPS beyond it; :mod:`~moldosc.serve.web.frames` computes what it shows,
:mod:`~moldosc.serve.web.sources` where the samples come from, :mod:`~moldosc.serve.web.auth` who may log
in, :mod:`~moldosc.serve.web.clients` what each page is sent and may ask.
"""
