# uavplan web service and workers. Build: docker build -t uavplan .
# API:    docker run -p 8000:8000 uavplan                      (embedded worker, SQLite in /data)
# Worker: docker run -e DATABASE_URL=postgresql+psycopg://... uavplan uavplan worker
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 \
    DATABASE_URL=sqlite:////data/uavplan.db WEIGHTS_DIR=/app/weights
WORKDIR /app

# Dependencies first (cached layer), then the code.
COPY pyproject.toml constraints.txt README.md ./
COPY models ./models
COPY app ./app
RUN pip install -c constraints.txt --extra-index-url https://download.pytorch.org/whl/cpu . \
    && useradd --create-home uavplan && mkdir -p /data && chown uavplan /data
COPY alembic.ini ./
COPY migrations ./migrations
COPY configs ./configs
COPY --chown=uavplan weights ./weights

USER uavplan
EXPOSE 8000
# Liveness: the process answers (/readyz also needs the database and a worker, other containers).
HEALTHCHECK --interval=10s --timeout=3s --start-period=60s CMD python -c \
    "import urllib.request,sys; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/livez').status != 200)"
CMD ["uavplan", "serve", "--host", "0.0.0.0", "--port", "8000"]
