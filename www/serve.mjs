// Serves the app (index.html, www/, shaders/) from the repository root on 127.0.0.1 only.
// No dependencies: Node's http and zlib modules. Usage: node www/serve.mjs [--port N]
// Text and wasm go out gzip-compressed when the browser accepts it (the wasm bundle shrinks
// about 4x), compressed once per file version and kept in memory; every response carries an
// ETag so that a reload revalidates with a 304 instead of downloading the bundle again.
// Also importable: `const { url, close } = await startServer({ port: 0 })` (tests).
import { createServer } from 'node:http';
import { readFile, stat } from 'node:fs/promises';
import { extname, join, normalize, resolve, sep } from 'node:path';
import { fileURLToPath } from 'node:url';
import { promisify } from 'node:util';
import { gzip } from 'node:zlib';

const gzipAsync = promisify(gzip);

const ROOT = resolve(fileURLToPath(new URL('..', import.meta.url)));

const TYPES = {
  '.html': 'text/html; charset=utf-8',
  '.js': 'text/javascript; charset=utf-8',
  '.mjs': 'text/javascript; charset=utf-8',
  '.css': 'text/css; charset=utf-8',
  '.json': 'application/json',
  '.wasm': 'application/wasm',
  '.wgsl': 'text/plain; charset=utf-8',
  '.svg': 'image/svg+xml',
  '.png': 'image/png',
  '.ts': 'text/plain; charset=utf-8',
};

// Only what the page needs is served: never the source tree, models or results.
const SERVED = ['index.html', 'www/', 'shaders/'];

function allowed(rel) {
  return SERVED.some((p) => (p.endsWith('/') ? rel.startsWith(p) : rel === p));
}

// PNG is already compressed; everything else the page loads compresses well.
const COMPRESSIBLE = new Set(['.html', '.js', '.mjs', '.css', '.json', '.wasm', '.wgsl', '.svg', '.ts']);

// file -> { etag, gz: Promise<Buffer> }: one compression per file version, shared by
// concurrent requests.
const gzipCache = new Map();

function gzipped(file, etag, body) {
  const hit = gzipCache.get(file);
  if (hit && hit.etag === etag) return hit.gz;
  const gz = gzipAsync(body, { level: 6 });
  gzipCache.set(file, { etag, gz });
  return gz;
}

// "gzip" listed in Accept-Encoding without q=0.
function acceptsGzip(req) {
  return String(req.headers['accept-encoding'] ?? '')
    .split(',')
    .map((entry) => entry.trim().toLowerCase().split(/\s*;\s*q\s*=\s*/))
    .some(([coding, q]) => coding === 'gzip' && (q === undefined || Number(q) > 0));
}

export async function startServer({ port = 8080, root = ROOT, quiet = true } = {}) {
  const server = createServer(async (req, res) => {
    try {
      const path = decodeURIComponent(new URL(req.url, 'http://x').pathname);
      let rel = normalize(path).replace(/^[/\\]+/, '');
      if (rel === '' || rel === '.') rel = 'index.html';
      const file = join(root, rel);
      if (!file.startsWith(root + sep) || !allowed(rel.split(sep).join('/'))) {
        res.writeHead(404).end('not found');
        return;
      }
      const info = await stat(file);
      if (!info.isFile()) throw new Error('not a file');
      const etag = `"${info.size.toString(16)}-${Math.floor(info.mtimeMs).toString(16)}"`;
      const headers = {
        'Content-Type': TYPES[extname(file)] ?? 'application/octet-stream',
        'Cache-Control': 'no-cache',
        ETag: etag,
        Vary: 'Accept-Encoding',
        // The page loads nothing from elsewhere; say so to the browser too.
        'Content-Security-Policy':
          "default-src 'self'; script-src 'self' 'wasm-unsafe-eval'; style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; connect-src 'self' blob: data:",
      };
      if (req.headers['if-none-match'] === etag) {
        res.writeHead(304, headers).end();
        if (!quiet) console.log(`${req.method} ${path} 304`);
        return;
      }
      let body = await readFile(file);
      if (COMPRESSIBLE.has(extname(file)) && acceptsGzip(req)) {
        body = await gzipped(file, etag, body);
        headers['Content-Encoding'] = 'gzip';
      }
      headers['Content-Length'] = body.length;
      res.writeHead(200, headers);
      res.end(req.method === 'HEAD' ? undefined : body);
      if (!quiet) console.log(`${req.method} ${path} 200`);
    } catch {
      res.writeHead(404).end('not found');
    }
  });
  await new Promise((ok, fail) => {
    server.once('error', fail);
    server.listen(port, '127.0.0.1', ok);
  });
  const url = `http://127.0.0.1:${server.address().port}/`;
  return { url, close: () => new Promise((ok) => server.close(ok)) };
}

if (process.argv[1] && resolve(process.argv[1]) === fileURLToPath(import.meta.url)) {
  const i = process.argv.indexOf('--port');
  const port = i > 0 ? Number(process.argv[i + 1]) : 8080;
  try {
    const { url } = await startServer({ port });
    console.log(`printmesh is served at ${url} (127.0.0.1 only; Ctrl-C stops it)`);
  } catch (e) {
    console.error(`cannot serve on 127.0.0.1:${port}: ${e.message}`);
    process.exit(1);
  }
}
