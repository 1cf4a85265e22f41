from moldosc import _core
