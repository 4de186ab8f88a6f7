// Serves the app (index.html, www/, shaders/) from the repository root on 127.0.0.1 only.
// No dependencies: Node's http and zlib modules. Usage: node www/serve.mjs [--port N] [--verbose]
// Text and wasm go out gzip-compressed when the browser accepts it (the wasm bundle shrinks
// about 4x), compressed once per file version and kept in memory; every response carries an
// ETag so that a reload revalidates with a 304 instead of downloading the bundle again.
// Also importable: `const { url, port, close } = await startServer({ port: 0 })` (tests).
//
// Safe to leave running on a user's machine (tests/browser/serve.test.mjs checks each rule):
// - files: a request path is decoded once and refused if it has `.`/`..`/empty/hidden
//   segments, backslashes, NUL or other control characters, or a colon; the file is then
//   resolved with realpath and served only if its real path lies inside the real root AND in
//   the served part of it (index.html, www/, shaders/), so a symlink out of the root (or into
//   the source tree) is refused with 403; only regular files are served.
// - methods: GET and HEAD; anything else gets 405 with `Allow: GET, HEAD`.
// - Host: only the loopback names of the bound port (127.0.0.1:PORT, localhost:PORT,
//   [::1]:PORT); any other Host (DNS rebinding), a missing or a repeated one gets 421.
// - headers on every response, errors included: X-Content-Type-Options: nosniff, a strict
//   Content-Security-Policy (CSP below), Referrer-Policy: no-referrer,
//   Cross-Origin-Opener-Policy and Cross-Origin-Resource-Policy: same-origin.
import { createServer } from 'node:http';
import { constants } from 'node:fs';
import { open, realpath } from 'node:fs/promises';
import { extname, join, relative, resolve, sep } from 'node:path';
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

// What the page may do: load its own scripts, styles, wasm and images, nothing from
// elsewhere, no inline script or style, no eval (only wasm compilation), no plugins, no
// <base>, no framing, no form submission. index.html and www/*.js satisfy it (no inline
// <script>, no on*= handlers, no style= attributes: styles are set through element.style).
export const CSP = [
  "default-src 'self'",
  "script-src 'self' 'wasm-unsafe-eval'",
  "style-src 'self'",
  "img-src 'self' data: blob:",
  "connect-src 'self'",
  "worker-src 'self' blob:",
  "object-src 'none'",
  "base-uri 'none'",
  "frame-ancestors 'none'",
  "form-action 'none'",
].join('; ');

// On every response (CSP too: it is inert on scripts and wasm, and covers an SVG or an error
// page opened on its own).
const SECURITY_HEADERS = {
  'X-Content-Type-Options': 'nosniff',
  'Content-Security-Policy': CSP,
  'Referrer-Policy': 'no-referrer',
  'Cross-Origin-Opener-Policy': 'same-origin',
  // Other sites cannot embed these files (<script src>, <img src>) either.
  'Cross-Origin-Resource-Policy': 'same-origin',
};

const ALLOW = 'GET, HEAD';

// file -> { etag, gz: Promise<Buffer> }: one compression per file version, shared by
// concurrent requests.
const gzipCache = new Map();

function gzipped(file, etag, body) {
  const hit = gzipCache.get(file);
  if (hit && hit.etag === etag) return hit.gz;
  const gz = gzipAsync(body, { level: 6 });
  gzipCache.set(file, { etag, gz });
  gz.catch(() => gzipCache.delete(file));
  return gz;
}

// "gzip" listed in Accept-Encoding without q=0.
function acceptsGzip(req) {
  return String(req.headers['accept-encoding'] ?? '')
    .split(',')
    .map((entry) => entry.trim().toLowerCase().split(/\s*;\s*q\s*=\s*/))
    .some(([coding, q]) => coding === 'gzip' && (q === undefined || Number(q) > 0));
}

// If-None-Match: "*" or a list of (possibly weak) entity tags.
function etagMatches(header, etag) {
  if (typeof header !== 'string') return false;
  if (header.trim() === '*') return true;
  return header.split(',').some((t) => t.trim().replace(/^W\//, '') === etag);
}

/**
 * The request target's path as a root-relative file name ('' is index.html), or null when it
 * is not a plain origin-form path: only `/seg/seg/...` with each segment non-empty, not `.` or
 * `..` or hidden (leading dot), and no backslash, colon, NUL or control character anywhere
 * after percent-decoding (once). The query string is ignored.
 */
export function requestPath(target) {
  if (typeof target !== 'string' || !target.startsWith('/')) return null; // absolute-form, '*'
  const end = target.search(/[?#]/);
  let path;
  try {
    path = decodeURIComponent(end < 0 ? target : target.slice(0, end));
  } catch {
    return null; // malformed percent-encoding
  }
  // eslint-disable-next-line no-control-regex
  if (/[\\:\u0000-\u001f\u007f]/.test(path)) return null;
  if (path === '/') return 'index.html';
  const parts = path.slice(1).split('/');
  if (parts.some((p) => p === '' || p.startsWith('.'))) return null;
  return parts.join('/');
}

function hostAllowed(req, port) {
  // Exactly one Host header (Node keeps only the first of several in req.headers).
  let count = 0;
  for (let i = 0; i < req.rawHeaders.length; i += 2) {
    if (req.rawHeaders[i].toLowerCase() === 'host') count += 1;
  }
  if (count !== 1) return false;
  const host = String(req.headers.host).toLowerCase();
  return ['127.0.0.1', 'localhost', '[::1]'].some((name) => host === `${name}:${port}` || (port === 80 && host === name));
}

function refuse(req, res, status, text, extra = {}) {
  const body = Buffer.from(`${text}\n`);
  res.writeHead(status, {
    ...SECURITY_HEADERS,
    'Content-Type': 'text/plain; charset=utf-8',
    'Content-Length': body.length,
    'Cache-Control': 'no-store',
    ...extra,
  });
  res.end(req.method === 'HEAD' ? undefined : body);
}

// A raw response for what never reaches the request handler (parse errors, CONNECT).
function rawResponse(status, reason, extra = {}) {
  const body = `${reason.toLowerCase()}\n`;
  const headers = {
    ...SECURITY_HEADERS,
    'Content-Type': 'text/plain; charset=utf-8',
    'Content-Length': Buffer.byteLength(body),
    'Cache-Control': 'no-store',
    Connection: 'close',
    ...extra,
  };
  const lines = Object.entries(headers).map(([k, v]) => `${k}: ${v}`);
  return `HTTP/1.1 ${status} ${reason}\r\n${lines.join('\r\n')}\r\n\r\n${body}`;
}

const NOT_FOUND_CODES = new Set(['ENOENT', 'ENOTDIR', 'EISDIR', 'ELOOP', 'ENAMETOOLONG', 'EACCES', 'EPERM']);
// Open the resolved path without following a symlink swapped in after realpath, and without
// blocking on a FIFO (POSIX; the fstat below then refuses anything but a regular file).
const OPEN_FLAGS = constants.O_RDONLY | (constants.O_NOFOLLOW ?? 0) | (constants.O_NONBLOCK ?? 0);

export async function startServer({ port = 8080, root = ROOT, quiet = true } = {}) {
  const realRoot = await realpath(root);
  const inside = realRoot.endsWith(sep) ? realRoot : realRoot + sep;
  let boundPort = port;
  const log = (req, status, note = '') => {
    if (!quiet) console.log(`${req.method} ${JSON.stringify(req.url)} ${status}${note ? ` (${note})` : ''}`);
  };

  // Node's own 400 for a missing Host would bypass the handler (and its headers): the handler
  // answers that itself.
  const server = createServer({ requireHostHeader: false }, async (req, res) => {
    try {
      if (!hostAllowed(req, boundPort)) {
        req.resume();
        refuse(req, res, 421, `misdirected request: this server answers only to http://127.0.0.1:${boundPort}/`, { Connection: 'close' });
        log(req, 421, `Host ${JSON.stringify(req.headers.host ?? null)}`);
        return;
      }
      if (req.method !== 'GET' && req.method !== 'HEAD') {
        req.resume();
        refuse(req, res, 405, 'method not allowed', { Allow: ALLOW, Connection: 'close' });
        log(req, 405);
        return;
      }
      const rel = requestPath(req.url);
      if (rel === null || !allowed(rel)) {
        refuse(req, res, 404, 'not found');
        log(req, 404);
        return;
      }
      let real;
      try {
        real = await realpath(join(realRoot, ...rel.split('/')));
      } catch (e) {
        if (!NOT_FOUND_CODES.has(e?.code)) throw e;
        refuse(req, res, 404, 'not found');
        log(req, 404);
        return;
      }
      // The real path (all symlinks resolved) must be inside the real root, in its served part.
      const realRel = relative(realRoot, real).split(sep).join('/');
      if (!real.startsWith(inside) || !allowed(realRel)) {
        refuse(req, res, 403, 'forbidden: resolves outside what this server serves');
        log(req, 403, `resolves to ${real}`);
        return;
      }
      await serveFile(req, res, real);
      log(req, res.statusCode);
    } catch (e) {
      if (res.headersSent) {
        res.destroy();
      } else if (NOT_FOUND_CODES.has(e?.code) || e?.code === 'ENOTFILE') {
        refuse(req, res, 404, 'not found');
      } else {
        refuse(req, res, 500, 'internal error');
        if (!quiet) console.error(e);
      }
    }
  });

  // Malformed requests (the parser's 400, oversized headers' 431) with the same headers.
  server.on('clientError', (err, socket) => {
    // As Node's default: no answer into a response already under way, or on a dead socket.
    if (!socket.writable || err?.code === 'ECONNRESET' || socket._httpMessage?.headersSent) {
      socket.destroy();
      return;
    }
    const status = err?.code === 'HPE_HEADER_OVERFLOW' ? [431, 'Request Header Fields Too Large']
      : err?.code === 'ERR_HTTP_REQUEST_TIMEOUT' ? [408, 'Request Timeout'] : [400, 'Bad Request'];
    socket.end(rawResponse(...status));
  });
  // CONNECT never reaches the request handler: answer it like any other method.
  server.on('connect', (req, socket) => {
    socket.end(rawResponse(405, 'Method Not Allowed', { Allow: ALLOW }));
  });

  await new Promise((ok, fail) => {
    server.once('error', fail);
    server.listen(port, '127.0.0.1', ok);
  });
  boundPort = server.address().port;
  const url = `http://127.0.0.1:${boundPort}/`;
  return { url, port: boundPort, close: () => new Promise((ok) => server.close(ok)) };
}

async function serveFile(req, res, file) {
  const handle = await open(file, OPEN_FLAGS);
  try {
    const info = await handle.stat();
    if (!info.isFile()) throw Object.assign(new Error('not a file'), { code: 'ENOTFILE' });
    const etag = `"${info.size.toString(16)}-${Math.floor(info.mtimeMs).toString(16)}"`;
    const headers = {
      ...SECURITY_HEADERS,
      'Content-Type': TYPES[extname(file)] ?? 'application/octet-stream',
      'Cache-Control': 'no-cache',
      ETag: etag,
      Vary: 'Accept-Encoding',
    };
    if (etagMatches(req.headers['if-none-match'], etag)) {
      res.writeHead(304, headers).end();
      return;
    }
    let body = await handle.readFile();
    if (COMPRESSIBLE.has(extname(file)) && acceptsGzip(req)) {
      body = await gzipped(file, etag, body);
      headers['Content-Encoding'] = 'gzip';
    }
    headers['Content-Length'] = body.length;
    res.writeHead(200, headers);
    res.end(req.method === 'HEAD' ? undefined : body);
  } finally {
    await handle.close();
  }
}

if (process.argv[1] && resolve(process.argv[1]) === fileURLToPath(import.meta.url)) {
  const i = process.argv.indexOf('--port');
  const port = i > 0 ? Number(process.argv[i + 1]) : 8080;
  if (!Number.isInteger(port) || port < 0 || port > 65535) {
    console.error(`--port wants a port number 0-65535, not ${JSON.stringify(process.argv[i + 1])}`);
    process.exit(2);
  }
  try {
    const { url } = await startServer({ port, quiet: !process.argv.includes('--verbose') });
    console.log(`printmesh is served at ${url} (127.0.0.1 only; Ctrl-C stops it)`);
  } catch (e) {
    console.error(`cannot serve on 127.0.0.1:${port}: ${e.message}`);
    process.exit(1);
  }
}
