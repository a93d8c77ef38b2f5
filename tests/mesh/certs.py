"""A swarm CA and certificates made with openssl for the security tests (docs/mesh.md shows the same)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path


def openssl_available() -> bool:
    return shutil.which("openssl") is not None


def _run(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True, timeout=30)


def make_ca(d: Path, name: str) -> None:
    _run("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes", "-days", "2",
         "-keyout", f"{name}.key", "-out", f"{name}.pem", "-subj", f"/CN={name}", cwd=d)


def make_cert(d: Path, cn: str, ca: str, file: str | None = None) -> None:
    f = file or cn
    _run("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes", "-keyout", f"{f}.key",
         "-out", f"{f}.csr", "-subj", f"/CN={cn}", cwd=d)
    (d / f"{f}.ext").write_text(f"subjectAltName=DNS:{cn},DNS:localhost,IP:127.0.0.1\n"
                                "basicConstraints=CA:FALSE\nextendedKeyUsage=serverAuth,clientAuth\n")
    _run("x509", "-req", "-in", f"{f}.csr", "-CA", f"{ca}.pem", "-CAkey", f"{ca}.key", "-CAcreateserial",
         "-out", f"{f}.pem", "-days", "2", "-extfile", f"{f}.ext", cwd=d)
