"""`bike8d serve`: a local web app to try the model on a photo and to label real photos (SPEC §5), over
a documented HTTP API. app.py builds the FastAPI app, labels.py owns annotations.json, uploads.py
refuses what should not be decoded, server.py runs it; static/ is the front end (plain HTML/JS/CSS).
Builds on predictor and photos; needs the `serve` extra (FastAPI, uvicorn, python-multipart)."""
