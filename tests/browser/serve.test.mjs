// The static server (www/serve.mjs) on its own, over real HTTP: what it serves, what it
// refuses, gzip and revalidation, and the hostile-input rules (paths and symlinks, methods,
// Host, security headers). Bytes are compared with the files on disk, decompressed with
// Node's zlib (independent of the server's compression path only in that it inflates). Odd
// requests that Node's HTTP client will not send (raw backslashes, NUL, no Host, CONNECT)
// go over a plain TCP socket. Last, static checks that index.html and www/*.js satisfy the
// Content-Security-Policy (no inline script, no on*= handlers, no style= attributes, no eval).
import { existsSync, mkdirSync, mkdtempSync, readFileSync, readdirSync, rmSync, symlinkSync, writeFileSync } from 'node:fs';
import { request } from 'node:http';
import { connect } from 'node:net';
import { tmpdir } from 'node:os';
import { join } from 'node:path';
import { fileURLToPath } from 'node:url';
import { gunzipSync } from 'node:zlib';
import { startServer } from '../../www/serve.mjs';

let failed = 0;
function check(name, ok, detail = '') {
  console.log(`${ok ? 'ok  ' : 'FAIL'} serve: ${name}${detail ? ` (${detail})` : ''}`);
  if (!ok) failed += 1;
}

/**
 * One request with Node's client, the path sent as written (not normalised by URL);
 * `headers.Host` overrides the Host, `setHost: false` drops it.
 */
function get(url, path, headers = {}, { method = 'GET', body, setHost = true } = {}) {
  const { hostname, port } = new URL(url);
  return new Promise((ok, fail) => {
    const req = request({ hostname, port, path, method, headers, setHost, agent: false }, (res) => {
      const chunks = [];
      res.on('data', (c) => chunks.push(c));
      res.on('end', () => ok({ status: res.statusCode, headers: res.headers, body: Buffer.concat(chunks) }));
    });
    req.on('error', fail);
    req.end(body);
  });
}

/** Raw bytes to the server, the whole answer back (the server closes or we stop after 2 s). */
function raw(port, text) {
  return new Promise((ok, fail) => {
    const socket = connect(port, '127.0.0.1');
    const chunks = [];
    const timer = setTimeout(() => socket.destroy(), 2000);
    socket.on('data', (c) => {
      chunks.push(c);
      // One response is enough: stop once its body (Content-Length) is complete.
      const all = Buffer.concat(chunks);
      const end = all.indexOf('\r\n\r\n');
      const len = /\r\ncontent-length:\s*(\d+)/i.exec(all.subarray(0, end).toString('latin1'));
      if (end >= 0 && len && all.length >= end + 4 + Number(len[1])) socket.destroy();
    });
    socket.on('error', fail);
    socket.on('close', () => {
      clearTimeout(timer);
      const all = Buffer.concat(chunks);
      const end = all.indexOf('\r\n\r\n');
      const head = all.subarray(0, end < 0 ? all.length : end).toString('latin1').split('\r\n');
      const headers = {};
      for (const line of head.slice(1)) {
        const i = line.indexOf(':');
        if (i > 0) headers[line.slice(0, i).trim().toLowerCase()] = line.slice(i + 1).trim();
      }
      ok({ status: Number(/^HTTP\/1\.[01] (\d{3})/.exec(head[0] ?? '')?.[1] ?? 0), headers, body: end < 0 ? Buffer.alloc(0) : all.subarray(end + 4) });
    });
    socket.write(text, 'latin1');
  });
}

const EXPECTED_CSP = {
  'default-src': ["'self'"],
  'script-src': ["'self'", "'wasm-unsafe-eval'"],
  'style-src': ["'self'"],
  'img-src': ["'self'", 'data:', 'blob:'],
  'connect-src': ["'self'"],
  'worker-src': ["'self'", 'blob:'],
  'object-src': ["'none'"],
  'base-uri': ["'none'"],
  'frame-ancestors': ["'none'"],
  'form-action': ["'none'"],
};

function parseCsp(value) {
  const out = {};
  for (const d of String(value ?? '').split(';')) {
    const [name, ...sources] = d.trim().split(/\s+/);
    if (name) out[name.toLowerCase()] = sources;
  }
  return out;
}

/** The security headers every response carries; '' when all are there, else what is missing. */
function missingSecurityHeaders(r) {
  const miss = [];
  if (r.headers['x-content-type-options'] !== 'nosniff') miss.push('nosniff');
  if (r.headers['referrer-policy'] !== 'no-referrer') miss.push('Referrer-Policy');
  if (r.headers['cross-origin-opener-policy'] !== 'same-origin') miss.push('COOP');
  if (!/default-src 'self'/.test(r.headers['content-security-policy'] ?? '')) miss.push('CSP');
  return miss.join(', ');
}

// ---------------------------------------------------------------------------------------
// 1. The repository's own root, as the page is served.
// ---------------------------------------------------------------------------------------
const server = await startServer({ port: 0 });
try {
  const index = readFileSync(new URL('../../index.html', import.meta.url));

  const plain = await get(server.url, '/');
  check('/ is index.html, uncompressed without Accept-Encoding', plain.status === 200 && plain.body.equals(index) && !plain.headers['content-encoding']);
  check('Content-Length matches the body', Number(plain.headers['content-length']) === plain.body.length);
  check('HTML is text/html', plain.headers['content-type'] === 'text/html; charset=utf-8', plain.headers['content-type']);

  // Rule 4: the policy, directive by directive (order free, nothing more, nothing less).
  const csp = parseCsp(plain.headers['content-security-policy']);
  for (const [name, sources] of Object.entries(EXPECTED_CSP)) {
    const got = csp[name] ?? [];
    check(`CSP ${name} is ${sources.join(' ')}`, got.length === sources.length && sources.every((s) => got.includes(s)), got.join(' ') || 'missing');
  }
  const extra = Object.keys(csp).filter((k) => !(k in EXPECTED_CSP));
  check('CSP has no other directive', extra.length === 0, extra.join(', '));
  check("CSP allows no 'unsafe-inline' and no 'unsafe-eval'", !/'unsafe-inline'|'unsafe-eval'/.test(plain.headers['content-security-policy'] ?? ''));
  check('200: nosniff, Referrer-Policy no-referrer, COOP same-origin, CSP', missingSecurityHeaders(plain) === '', missingSecurityHeaders(plain));
  check('200: Cross-Origin-Resource-Policy same-origin', plain.headers['cross-origin-resource-policy'] === 'same-origin');

  // Rule 5: what the server did before keeps working.
  const gz = await get(server.url, '/index.html', { 'Accept-Encoding': 'br, gzip;q=0.8' });
  check('gzip when accepted, inflates to the file', gz.headers['content-encoding'] === 'gzip' && gunzipSync(gz.body).equals(index), `${gz.body.length} of ${index.length} bytes`);
  const refused = await get(server.url, '/index.html', { 'Accept-Encoding': 'gzip;q=0' });
  check('no gzip when refused with q=0', !refused.headers['content-encoding'] && refused.body.equals(index));

  const etag = plain.headers.etag;
  const again = await get(server.url, '/index.html', { 'If-None-Match': etag });
  check('a matching If-None-Match gives 304 with no body', again.status === 304 && again.body.length === 0, `ETag ${etag}`);
  check('304: the security headers too', missingSecurityHeaders(again) === '', missingSecurityHeaders(again));
  const listed = await get(server.url, '/index.html', { 'If-None-Match': `"other", W/${etag}` });
  check('an If-None-Match list (weak entry) containing the ETag gives 304', listed.status === 304);
  const stale = await get(server.url, '/index.html', { 'If-None-Match': '"stale"' });
  check('a stale ETag gives the file', stale.status === 200 && stale.body.equals(index));

  const head = await get(server.url, '/index.html', { 'Accept-Encoding': 'gzip' }, { method: 'HEAD' });
  check('HEAD: headers of the GET, no body', head.status === 200 && head.body.length === 0 && head.headers.etag === etag && head.headers['content-encoding'] === 'gzip' && Number(head.headers['content-length']) === gz.body.length && missingSecurityHeaders(head) === '');

  const css = await get(server.url, '/www/style.css');
  check('CSS is text/css with nosniff', css.status === 200 && css.headers['content-type'] === 'text/css; charset=utf-8' && css.headers['x-content-type-options'] === 'nosniff');
  const js = await get(server.url, '/www/app.js');
  check('JS is text/javascript with nosniff', js.status === 200 && js.headers['content-type'] === 'text/javascript; charset=utf-8' && js.headers['x-content-type-options'] === 'nosniff');

  const pkg = new URL('../../www/pkg/', import.meta.url);
  const wasm = existsSync(pkg) ? readdirSync(pkg).find((f) => f.endsWith('.wasm')) : undefined;
  if (wasm) {
    const bytes = readFileSync(new URL(`../../www/pkg/${wasm}`, import.meta.url));
    const r = await get(server.url, `/www/pkg/${wasm}`, { 'Accept-Encoding': 'gzip, deflate' });
    check('the wasm bundle goes out gzip with its MIME type and inflates exactly', r.headers['content-type'] === 'application/wasm' && r.headers['content-encoding'] === 'gzip' && gunzipSync(r.body).equals(bytes), `${(bytes.length / 1e6).toFixed(1)} MB -> ${(r.body.length / 1e6).toFixed(1)} MB`);
  } else {
    console.log('skip serve: www/pkg has no wasm bundle yet (the temporary root below checks wasm with a stand-in)');
  }

  for (const path of ['/Cargo.toml', '/src/lib.rs', '/models/heart.safetensors', '/www/../Cargo.toml', '/%2e%2e/%2e%2e/etc/passwd', '/www/', '/nothing.html']) {
    const r = await get(server.url, path);
    check(`${path} is not served`, r.status === 404, `${r.status}`);
  }
  const missing = await get(server.url, '/nothing.html');
  check('404: the security headers too', missingSecurityHeaders(missing) === '', missingSecurityHeaders(missing));
  check('listens on 127.0.0.1 only', new URL(server.url).hostname === '127.0.0.1', server.url);
} finally {
  await server.close();
}

// ---------------------------------------------------------------------------------------
// 2. A temporary root with symlinks in and out, reached through a symlink itself.
// ---------------------------------------------------------------------------------------
const SECRET_OUT = 'SECRET-OUTSIDE-THE-ROOT';
const SECRET_IN = 'SECRET-IN-THE-ROOT-BUT-NOT-SERVED';
const base = mkdtempSync(join(tmpdir(), 'printmesh-serve-'));
try {
  const root = join(base, 'root');
  const outside = join(base, 'outside');
  for (const d of [join(root, 'www', 'pkg'), join(root, 'shaders'), join(root, 'src'), outside]) mkdirSync(d, { recursive: true });
  writeFileSync(join(outside, 'secret.txt'), SECRET_OUT);
  writeFileSync(join(root, 'secret.txt'), SECRET_IN);
  writeFileSync(join(root, 'src', 'lib.rs'), SECRET_IN);
  writeFileSync(join(root, 'www', '.hidden'), SECRET_IN);
  const page = '<!doctype html><title>t</title><script type="module" src="www/app.js"></script>\n'.repeat(20);
  writeFileSync(join(root, 'index.html'), page);
  const appJs = 'export const answer = 42;\n'.repeat(50);
  writeFileSync(join(root, 'www', 'app.js'), appJs);
  writeFileSync(join(root, 'shaders', 'mesh.wgsl'), '@vertex fn main() {}\n'.repeat(20));
  // A stand-in wasm module: the magic and version, then compressible filler.
  const wasmBytes = Buffer.concat([Buffer.from([0, 0x61, 0x73, 0x6d, 1, 0, 0, 0]), Buffer.alloc(64 * 1024, 7)]);
  writeFileSync(join(root, 'www', 'pkg', 'stand_in_bg.wasm'), wasmBytes);
  symlinkSync(join(outside, 'secret.txt'), join(root, 'www', 'escape.txt')); // file out of the root
  symlinkSync(outside, join(root, 'www', 'escape-dir')); // directory out of the root
  symlinkSync('../secret.txt', join(root, 'www', 'inside.txt')); // into the root's unserved part
  symlinkSync('../src', join(root, 'www', 'src-dir'));
  symlinkSync('app.js', join(root, 'www', 'alias.js')); // inside, served part: fine
  symlinkSync('nowhere.txt', join(root, 'www', 'dangling.txt'));
  symlinkSync('loop.txt', join(root, 'www', 'loop.txt'));
  symlinkSync(root, join(base, 'root-link')); // the root itself through a symlink

  const t = await startServer({ port: 0, root: join(base, 'root-link') });
  const port = Number(new URL(t.url).port);
  try {
    const ok = await get(t.url, '/');
    check('temp root (given through a symlink): / is its index.html', ok.status === 200 && ok.body.toString() === page);
    const alias = await get(t.url, '/www/alias.js');
    check('a symlink that stays inside the served part is served', alias.status === 200 && alias.body.toString() === appJs);
    const w = await get(t.url, '/www/pkg/stand_in_bg.wasm', { 'Accept-Encoding': 'gzip' });
    check('wasm: application/wasm, gzip, inflates exactly', w.status === 200 && w.headers['content-type'] === 'application/wasm' && w.headers['content-encoding'] === 'gzip' && gunzipSync(w.body).equals(wasmBytes), `${wasmBytes.length} -> ${w.body.length} bytes`);
    const wgsl = await get(t.url, '/shaders/mesh.wgsl');
    check('shaders/ served as text/plain', wgsl.status === 200 && wgsl.headers['content-type'] === 'text/plain; charset=utf-8');
    const q = await get(t.url, '/www/app.js?v=1#x');
    check('a query string is ignored', q.status === 200 && q.body.toString() === appJs);

    // Rule 1: paths. Each is refused with 400, 403 or 404, no file content, the headers on.
    const leaks = (r) => [SECRET_OUT, SECRET_IN, 'answer = 42', '<!doctype'].some((s) => r.body.includes(s));
    const viaClient = [
      ['/www/escape.txt', 'symlink to a file outside the root', 403],
      ['/www/escape-dir/secret.txt', 'symlinked directory outside the root', 403],
      ['/www/inside.txt', 'symlink into the unserved part of the root', 403],
      ['/www/src-dir/lib.rs', 'symlinked directory into the unserved part', 403],
      ['/www/dangling.txt', 'dangling symlink', 404],
      ['/www/loop.txt', 'symlink loop', 404],
      ['/secret.txt', 'a file outside the served part', 404],
      ['/src/lib.rs', 'the source tree', 404],
      ['/www/.hidden', 'a hidden file', 404],
      ['/www/pkg', 'a directory', 404],
      ['/www/../secret.txt', '..', 404],
      ['/www/./app.js', 'a . segment', 404],
      ['/www/%2e%2e/secret.txt', 'encoded %2e%2e', 404],
      ['/www/%2E%2E/secret.txt', 'encoded %2E%2E', 404],
      ['/%2e%2e/outside/secret.txt', 'encoded .. at the top', 404],
      ['/www/..%2fsecret.txt', 'encoded slash after ..', 404],
      ['/www%2f..%2fsecret.txt', 'encoded slashes', 404],
      ['/www/%252e%252e/secret.txt', 'double-encoded .. (decoded once only)', 404],
      ['/www/..%5csecret.txt', 'encoded backslash', 404],
      ['/www/app.js%00', 'encoded NUL', 404],
      ['/www/app.js%00.png', 'encoded NUL before an extension', 404],
      ['//etc/passwd', 'a doubled slash (absolute path)', 404],
      [`/${join(outside, 'secret.txt')}`, 'an absolute file-system path', 404],
      [`/${encodeURIComponent(join(outside, 'secret.txt'))}`, 'an encoded absolute path', 404],
      ['/C:/Windows/win.ini', 'a drive letter', 404],
      ['/www/%', 'malformed percent-encoding', 404],
      ['/www/%zz', 'malformed percent-encoding', 404],
    ];
    for (const [path, what, want] of viaClient) {
      const r = await get(t.url, path);
      check(`${what}: ${path} refused`, r.status === want && !leaks(r) && missingSecurityHeaders(r) === '', `${r.status}, want ${want}`);
    }
    const hostLine = `Host: 127.0.0.1:${port}\r\n`;
    const viaSocket = [
      ['/www\\..\\secret.txt', 'raw backslashes'],
      ['/www/..\\..\\outside\\secret.txt', 'raw backslashes out of the root'],
      ['/www/app.js\0', 'a raw NUL'],
      [`http://127.0.0.1:${port}/www/app.js`, 'absolute-form request target'],
      [`http://127.0.0.1:${port}/www/../secret.txt`, 'absolute-form with ..'],
      ['www/app.js', 'a target without a leading slash'],
      ['*', 'asterisk-form'],
    ];
    for (const [target, what] of viaSocket) {
      const r = await raw(port, `GET ${target} HTTP/1.1\r\n${hostLine}Connection: close\r\n\r\n`);
      check(`${what}: ${JSON.stringify(target)} refused`, [400, 403, 404].includes(r.status) && !leaks(r) && missingSecurityHeaders(r) === '', `${r.status}`);
    }

    // Rule 2: methods.
    for (const method of ['POST', 'PUT', 'DELETE', 'OPTIONS', 'PATCH', 'TRACE', 'PROPFIND']) {
      // A body with its length (Node's client sends DELETE/OPTIONS bodies without one).
      const body = method === 'TRACE' ? undefined : 'x'.repeat(1000);
      const r = await get(t.url, '/index.html', body ? { 'Content-Type': 'text/plain', 'Content-Length': body.length } : {}, { method, body });
      check(`${method} gets 405 with Allow: GET, HEAD`, r.status === 405 && r.headers.allow === 'GET, HEAD' && !leaks(r) && missingSecurityHeaders(r) === '', `${r.status}, Allow ${r.headers.allow}`);
    }
    const connectR = await raw(port, `CONNECT 127.0.0.1:22 HTTP/1.1\r\n${hostLine}\r\n`);
    check('CONNECT gets 405 with Allow: GET, HEAD', connectR.status === 405 && connectR.headers.allow === 'GET, HEAD' && missingSecurityHeaders(connectR) === '', `${connectR.status}`);
    const headOk = await get(t.url, '/www/app.js', {}, { method: 'HEAD' });
    check('HEAD is allowed (200, no body)', headOk.status === 200 && headOk.body.length === 0 && Number(headOk.headers['content-length']) === appJs.length);

    // Rule 3: Host.
    for (const host of [`127.0.0.1:${port}`, `localhost:${port}`, `[::1]:${port}`, `LocalHost:${port}`]) {
      const r = await get(t.url, '/', { Host: host });
      check(`Host ${host} is served`, r.status === 200 && r.body.toString() === page, `${r.status}`);
    }
    const badHosts = ['evil.example', `evil.example:${port}`, `127.0.0.1.evil.example:${port}`, `localhost.evil.example:${port}`,
      `localhost.:${port}`, '127.0.0.1', 'localhost', `127.0.0.1:${port + 1}`, `127.0.0.2:${port}`, `0.0.0.0:${port}`,
      `192.168.1.10:${port}`, `[::ffff:127.0.0.1]:${port}`, `127.0.0.1:${port}@evil.example`];
    for (const host of badHosts) {
      const r = await get(t.url, '/', { Host: host });
      check(`Host ${JSON.stringify(host)} is refused with 421, no content`, r.status === 421 && !leaks(r) && missingSecurityHeaders(r) === '', `${r.status}`);
    }
    const rebindPost = await get(t.url, '/', { Host: 'evil.example', 'Content-Length': 1 }, { method: 'POST', body: 'x' });
    check('a rebinding POST is refused too', rebindPost.status === 421 && !leaks(rebindPost));
    const noHost11 = await raw(port, 'GET /www/app.js HTTP/1.1\r\nConnection: close\r\n\r\n');
    check('HTTP/1.1 without Host is refused with 421, no content', noHost11.status === 421 && !leaks(noHost11) && missingSecurityHeaders(noHost11) === '', `${noHost11.status}`);
    const emptyHost = await raw(port, 'GET /www/app.js HTTP/1.1\r\nHost:\r\nConnection: close\r\n\r\n');
    check('an empty Host is refused with 421, no content', emptyHost.status === 421 && !leaks(emptyHost), `${emptyHost.status}`);
    const noHost10 = await raw(port, 'GET /www/app.js HTTP/1.0\r\n\r\n');
    check('HTTP/1.0 without Host is refused with 421, no content', noHost10.status === 421 && !leaks(noHost10), `${noHost10.status}`);
    const twoHosts = await raw(port, `GET /www/app.js HTTP/1.1\r\n${hostLine}Host: evil.example\r\nConnection: close\r\n\r\n`);
    check('two Host headers are refused, no content', [400, 421].includes(twoHosts.status) && !leaks(twoHosts), `${twoHosts.status}`);
    const noHostHead = await get(t.url, '/', {}, { method: 'HEAD', setHost: false });
    check('HEAD without Host is refused with 421', noHostHead.status === 421 && noHostHead.body.length === 0);

    // Rule 4 on the refusals not covered above: 403, 405 and the parser's 400.
    const forbidden = await get(t.url, '/www/escape.txt');
    check('403: the security headers', forbidden.status === 403 && missingSecurityHeaders(forbidden) === '');
    const garbage = await raw(port, 'NOT HTTP AT ALL\r\n\r\n');
    check("a request Node's parser rejects: 400 with the security headers", garbage.status === 400 && missingSecurityHeaders(garbage) === '', `${garbage.status}`);
    const w304 = await get(t.url, '/www/pkg/stand_in_bg.wasm', { 'If-None-Match': w.headers.etag });
    check('wasm 304: nosniff and the others', w304.status === 304 && missingSecurityHeaders(w304) === '');
  } finally {
    await t.close();
  }
} finally {
  rmSync(base, { recursive: true, force: true });
}

// ---------------------------------------------------------------------------------------
// 3. The page satisfies the CSP: static checks of index.html and www/*.js (the generated
//    www/pkg is not checked here; the browser end-to-end test loads it under the policy).
// ---------------------------------------------------------------------------------------
{
  const html = readFileSync(new URL('../../index.html', import.meta.url), 'utf8').replace(/<!--[\s\S]*?-->/g, '');
  const tags = html.match(/<[a-zA-Z][^>]*>/g) ?? [];
  const scripts = [...html.matchAll(/<script\b([^>]*)>([\s\S]*?)<\/script\s*>/gi)];
  const inlineScripts = scripts.filter(([, attrs, body]) => !/\bsrc\s*=/i.test(attrs) || body.trim() !== '');
  check('index.html: no inline <script> (every script has src and no body)', scripts.length > 0 && inlineScripts.length === 0, `${scripts.length} script(s), ${inlineScripts.length} inline`);
  const handlers = tags.filter((tag) => /\son[a-z]+\s*=/i.test(tag));
  check('index.html: no on*= event-handler attributes', handlers.length === 0, handlers.slice(0, 3).join(' '));
  const styled = tags.filter((tag) => /\sstyle\s*=/i.test(tag));
  check('index.html: no style= attributes', styled.length === 0, styled.slice(0, 3).join(' '));
  check('index.html: no <style> element', !/<style\b/i.test(html));
  check('index.html: no javascript: URLs', !/javascript:/i.test(html));
  const external = tags.filter((tag) => /\s(?:src|href)\s*=\s*["']?(?:https?:)?\/\//i.test(tag));
  check('index.html: loads nothing from another origin', external.length === 0, external.slice(0, 3).join(' '));

  const jsFiles = [];
  const walk = (dir) => {
    for (const e of readdirSync(dir, { withFileTypes: true })) {
      if (e.isDirectory() && e.name !== 'pkg') walk(join(dir, e.name));
      else if (e.isFile() && /\.m?js$/.test(e.name) && e.name !== 'serve.mjs') jsFiles.push(join(dir, e.name));
    }
  };
  const www = fileURLToPath(new URL('../../www/', import.meta.url));
  walk(www);
  const rules = [
    [/(?<![\w.$])eval\s*\(/, 'eval('],
    [/\bnew\s+Function\b|(?<![\w.$])Function\s*\(/, 'new Function'],
    [/\bset(?:Timeout|Interval)\s*\(\s*['"`]/, 'string timer'],
    [/\.setAttribute\s*\(\s*['"`](?:style|on[a-z]+)['"`]/i, 'setAttribute(style/on*)'],
    [/\b(?:innerHTML|outerHTML)\s*=|insertAdjacentHTML|document\.write/, 'HTML strings'],
    [/(?:src|href)\s*=\s*['"`]javascript:/i, 'javascript: URL'],
  ];
  const hits = [];
  for (const f of jsFiles) {
    const text = readFileSync(f, 'utf8').replace(/^\s*\/\/.*$/gm, '');
    for (const [re, what] of rules) if (re.test(text)) hits.push(`${f.slice(www.length)}: ${what}`);
  }
  check(`www/**/*.js (${jsFiles.length} files, not pkg/): no eval, new Function, string timers, inline styles/handlers by attribute, HTML strings`, jsFiles.length > 0 && hits.length === 0, hits.join('; '));
}

if (failed) {
  console.error(`serve: ${failed} check(s) failed`);
  process.exit(1);
}
console.log('serve: all checks passed');
