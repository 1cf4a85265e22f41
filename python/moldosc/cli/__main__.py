from moldosc.cli import run

run()
