# motionlab: the pinned environment, serving the lab. (First draft: the scale issue finishes it.)
FROM python:3.11-slim-bookworm

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 \
    MPLBACKEND=Agg MOTIONLAB_DATA=/data

RUN useradd --create-home --uid 1000 motionlab
WORKDIR /app

COPY pyproject.toml requirements.lock README.md ./
COPY app ./app
COPY controllers ./controllers
COPY scenes ./scenes
COPY static ./static
RUN pip install -c requirements.lock .

USER motionlab
VOLUME ["/data"]
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s --retries=3 \
  CMD ["python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/health', timeout=4)"]
CMD ["motionlab", "serve", "--host", "0.0.0.0", "--port", "8000"]
