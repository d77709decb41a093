# PLBA Console: one service, one uvicorn worker. The console keeps HTTP, the 3D views'
# websocket relay, the learners and the database; each running session's mission and viser
# server run in a Ray actor (PLBA_EXECUTOR=ray: app.services.ray_sessions) of a local Ray
# that the console starts in this container at start and stops at exit (PLBA_RAY_ADDRESS
# empty). The viser servers listen on 127.0.0.1 inside the container: participants reach
# them through the console on port 8000 alone.
services:
  console:
    build:
      context: .
      dockerfile: Dockerfile
    image: plba-console:latest
    # requirements.lock was compiled for linux/amd64 (its CPU torch has that one wheel).
    platform: linux/amd64
    command: ["python", "-m", "app"]
    environment:
      PLBA_HOST: "0.0.0.0"
      PLBA_PORT: "8000"
      PLBA_DB_PATH: /srv/plba/var/plba.sqlite
      PLBA_ADMIN_TOKEN: ${PLBA_ADMIN_TOKEN:?set PLBA_ADMIN_TOKEN}
      PLBA_PUBLIC_URL: ${PLBA_PUBLIC_URL:-http://127.0.0.1:8000}
      PLBA_EXECUTOR: ray
      PLBA_RAY_ADDRESS: ""
      # Ray sizes its object store at 30 % of the memory it sees and puts it in /dev/shm
      # only if it fits there (else in /tmp, slowly; above 10 GB it refuses to start). The
      # console keeps little there (each study's site, about 12 MB, and the sessions'
      # messages): 1 GB, inside shm_size below on any host.
      RAY_DEFAULT_OBJECT_STORE_MAX_MEMORY_BYTES: "1000000000"
    # Ray's object store lives in /dev/shm; Docker's default is 64 MB.
    shm_size: "2gb"
    # An init as PID 1 (tini): it passes docker stop's SIGTERM to the console alone (which
    # stops Ray itself) and reaps the orphaned processes Ray leaves.
    init: true
    # docker stop sends SIGTERM: uvicorn stops serving, then the console pauses every
    # running session (its mission's last rows and state written, its open question
    # withdrawn, a session_paused event; its page resumes it when the console is back)
    # and stops Ray. That took 3 to 4 s with 2 to 24 sessions on a 2-core machine
    # (tests/app/test_sigterm.py); Docker's SIGKILL comes only after this grace period.
    stop_signal: SIGTERM
    stop_grace_period: 30s
    ports:
      - "8000:8000"
    volumes:
      - plba-var:/srv/plba/var
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health', timeout=3)"]
      interval: 30s
      timeout: 5s
      retries: 3
      # torch and Ray's head took 15 to 20 s to come up on 2 cores.
      start_period: 60s
    restart: unless-stopped

volumes:
  plba-var:
