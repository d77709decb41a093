# PLBA Console: one service, one uvicorn worker (sessions run as threads of it).
services:
  console:
    build:
      context: .
      dockerfile: Dockerfile
    image: plba-console:latest
    command: ["python", "-m", "app"]
    environment:
      PLBA_HOST: "0.0.0.0"
      PLBA_PORT: "8000"
      PLBA_DB_PATH: /srv/plba/var/plba.sqlite
      PLBA_ADMIN_TOKEN: ${PLBA_ADMIN_TOKEN:?set PLBA_ADMIN_TOKEN}
      PLBA_PUBLIC_URL: ${PLBA_PUBLIC_URL:-http://127.0.0.1:8000}
    ports:
      - "8000:8000"
    volumes:
      - plba-var:/srv/plba/var
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health', timeout=3)"]
      interval: 30s
      timeout: 5s
      retries: 3
      start_period: 20s
    restart: unless-stopped

volumes:
  plba-var:
