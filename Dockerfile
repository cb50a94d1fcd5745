# The console for a lab deployment: API, worker and GUI in one container.
FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md alembic.ini ./
COPY backend backend
COPY alembic alembic
COPY profiles profiles
COPY frontend frontend
RUN pip install --no-cache-dir -e .
ENV LOADSIM_DATA_DIR=/data
VOLUME /data
EXPOSE 8000
# Migrations run at start-up (upgrade to head) before the API serves.
CMD ["loadsim", "serve", "--host", "0.0.0.0", "--port", "8000"]
