# vmatch service image: slim Python 3.11 with Mesa's EGL (llvmpipe) for headless rendering.
FROM python:3.11-slim

RUN apt-get update \
 && apt-get install -y --no-install-recommends libegl1 libgl1-mesa-dri libegl-mesa0 libglib2.0-0 \
 && rm -rf /var/lib/apt/lists/*

WORKDIR /srv/vmatch
COPY pyproject.toml README.md alembic.ini ./
COPY engine ./engine
COPY app ./app
COPY migrations ./migrations
COPY static ./static
# Editable install: static/ and migrations/ are found beside the sources. The extras add the
# queue (Celery + Redis client, for `vmatch worker`) and the PostgreSQL driver.
RUN pip install --no-cache-dir -e '.[queue,postgres]'

ENV VMATCH_DATA_DIR=/data \
    PYTHONUNBUFFERED=1
VOLUME /data
EXPOSE 8000
# Inside a container the service must listen beyond loopback to be reachable via -p.
# The same image runs queue workers: `vmatch worker` (compose.yaml).
CMD ["vmatch", "serve", "--host", "0.0.0.0", "--port", "8000"]
