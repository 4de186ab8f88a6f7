// Serves the app (index.html, www/, shaders/) from the repository root on 127.0.0.1 only.
// No dependencies: Node's http module. Usage: node www/serve.mjs [--port N]
// Also importable: `const { url, close } = await startServer({ port: 0 })` (tests).
import { createServer } from 'node:http';
import { readFile, stat } from 'node:fs/promises';
import { extname, join, normalize, resolve, sep } from 'node:path';
import { fileURLToPath } from 'node:url';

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
      const body = await readFile(file);
      res.writeHead(200, {
        'Content-Type': TYPES[extname(file)] ?? 'application/octet-stream',
        'Content-Length': body.length,
        'Cache-Control': 'no-cache',
        // The page loads nothing from elsewhere; say so to the browser too.
        'Content-Security-Policy':
          "default-src 'self'; script-src 'self' 'wasm-unsafe-eval'; style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; connect-src 'self' blob: data:",
      });
      res.end(body);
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
