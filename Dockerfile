FROM python:3.11-slim
WORKDIR /srv/plba
COPY pyproject.toml README.md ./
COPY app app
COPY sim sim
COPY models models
COPY db db
COPY frontend frontend
# torch pinned first, as in the Makefile; the project then installs its other dependencies.
RUN pip install --no-cache-dir torch==2.13.0 && pip install --no-cache-dir .
EXPOSE 8000
CMD ["python", "-m", "app"]
